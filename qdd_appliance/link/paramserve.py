"""The appliance's side of MAVLink's parameter protocol: :class:`ParamServer`.

On the link service's thread: PARAM_REQUEST_LIST and PARAM_REQUEST_READ are answered
from the appliance's :meth:`~.attached.AttachedAppliance.parameters` through the
:class:`~.params.ParamTable`; a PARAM_SET the table accepts goes to the loop
(:meth:`~.attached.AttachedAppliance.submit_param`), whose verdict comes back on the
service's reply queue (:class:`ParamReply`) and is answered by PARAM_VALUE (the new
value, or the unchanged old one and a STATUSTEXT naming the reason); an accepted set
is saved in the :class:`~.params.ParamStore`, if there is one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ..safety.machine import Verdict
from .attached import AttachedAppliance
from .dialect import qdd as mav2
from .params import ParamEntry, ParamRequest, ParamStore, ParamStoreError, ParamTable
from .publisher import Publisher

PARAM_REQUESTS = (mav2.MAVLink_param_request_list_message,
                  mav2.MAVLink_param_request_read_message, mav2.MAVLink_param_set_message)


@dataclass(frozen=True, slots=True)
class ParamReply:
    """The loop's verdict on a PARAM_SET."""

    entry: ParamEntry
    value: float
    verdict: Verdict
    now_value: float  # the parameter's value right after the loop handled the set


class ParamServer:
    """Answers parameter requests for ``app`` on ``key`` (the device's ack key);
    ``put`` hands a :class:`ParamReply` from the loop's thread to the service's."""

    def __init__(self, app: AttachedAppliance, table: ParamTable, store: ParamStore | None,
                 key: str, *, put: Callable[[ParamReply], None],
                 say: Callable[[str], None]) -> None:
        self.app, self.table, self.store, self.key = app, table, store, key
        self._put, self._say = put, say
        self.saved = self.save_errors = 0

    def request(self, pub: Publisher, msg: ParamRequest) -> None:
        app, table = self.app, self.table
        if isinstance(msg, mav2.MAVLink_param_request_list_message):
            for pv in table.list_messages(app.parameters()):
                pub.offer(self.key, pv, "ack")
        elif isinstance(msg, mav2.MAVLink_param_request_read_message):
            entry = table.lookup(msg.param_id, msg.param_index)
            if entry is None:
                pub.statustext(self.key, mav2.MAV_SEVERITY_WARNING,
                               f"unknown parameter {msg.param_id!r} "
                               f"(index {msg.param_index})", "ack")
                return
            pub.offer(self.key, table.value_message(
                entry, app.parameters().get(entry.key, math.nan)), "ack")
        else:
            self._set(pub, msg)

    def _set(self, pub: Publisher, msg: mav2.MAVLink_param_set_message) -> None:
        app, table = self.app, self.table
        parsed = table.parse_set(msg)
        if isinstance(parsed, str):
            known = table.by_id(msg.param_id)
            if known is not None:  # answered with the old value, as any refusal
                pub.offer(self.key, table.value_message(
                    known, app.parameters().get(known.key, math.nan)), "ack")
            pub.statustext(self.key, mav2.MAV_SEVERITY_WARNING,
                           f"PARAM_SET refused: {parsed}", "ack")
            return
        entry, value = parsed
        put, params = self._put, app.parameters

        def reply(verdict: Verdict) -> None:  # the loop's thread: one dict copy, one put
            put(ParamReply(entry, value, verdict, params().get(entry.key, math.nan)))

        app.submit_param(entry.key, value, reply=reply)

    def answer(self, pub: Publisher, r: ParamReply) -> None:
        """PARAM_VALUE for the loop's verdict; an accepted value is saved."""
        pub.offer(self.key, self.table.value_message(r.entry, r.now_value), "ack")
        if not r.verdict.accepted:
            pub.statustext(self.key, mav2.MAV_SEVERITY_WARNING,
                           f"{r.entry.param_id} refused: {r.verdict.reason}", "ack")
            return
        if self.store is None:
            return
        try:
            self.store.set(r.entry.key, r.value)
        except ParamStoreError as exc:
            self.save_errors += 1
            pub.statustext(self.key, mav2.MAV_SEVERITY_ERROR,
                           f"{r.entry.param_id} applied, not saved: {exc}", "ack")
            self._say(f"link: {exc}")
        else:
            self.saved += 1


__all__ = ["PARAM_REQUESTS", "ParamReply", "ParamServer"]
