"""The operator's parameter requests over one device's link (MAVLink's parameter
protocol): list, get by name, set with the echo. :class:`ParamClient` is
:class:`~.operator.Operator`'s; one request at a time per device (its lock)."""

from __future__ import annotations

import math
from collections.abc import Callable

from ...errors import LinkError
from ..dialect import qdd as mav2
from ..frames import Message
from .devicelink import DeviceLink
from .requests import (
    NoReply,
    ParamSetResult,
    ParamValue,
    UnknownParam,
    float32,
    param_id,
    unknown_param_text,
)

#: After a refusal, wait this long for the STATUSTEXT that says why.
REASON_GRACE_S = 0.3


class ParamClient:
    """Parameter requests through ``link`` (a device's :class:`DeviceLink`), ``send``
    (packs, signs and publishes one message) and ``wait_for`` (the device listens)."""

    def __init__(self, link: Callable[[str], DeviceLink],
                 send: Callable[[DeviceLink, Message], None],
                 wait_for: Callable[[str, float], bool],
                 monotonic: Callable[[], float]) -> None:
        self._link, self._send, self.wait_for = link, send, wait_for
        self._monotonic = monotonic
        self._param_types: dict[tuple[str, str], int] = {}

    def list_params(self, device: str, *, timeout: float = 1.0,
                   retries: int = 3) -> list[ParamValue]:
        """Every parameter, by index; missing ones are asked for one by one.

        ``timeout`` is the quiet time that ends a round. NoReply if none came or some
        are still missing after ``retries`` rounds.
        """
        dl = self._link(device)
        got: dict[int, ParamValue] = {}
        count: int | None = None
        with dl.request_lock:
            self.wait_for(device, timeout)
            dl.drain()
            for round_no in range(max(0, retries) + 1):
                if count is None:
                    self._send(dl, mav2.MAVLink_param_request_list_message(*dl.target))
                else:
                    for i in sorted(set(range(count)) - set(got)):
                        self._send(dl, mav2.MAVLink_param_request_read_message(
                            *dl.target, b"", i))
                count = self._collect(dl, got, count, timeout)
                if count is not None and len(got) >= count:
                    return [got[i] for i in sorted(got)]
                if round_no == retries:
                    break
        if count is None:
            raise NoReply(f"{device}: no PARAM_VALUE after {retries + 1} requests")
        missing = sorted(set(range(count)) - set(got))
        raise NoReply(f"{device}: parameters {missing} of {count} never arrived")

    def _collect(self, dl: DeviceLink, got: dict[int, ParamValue], count: int | None,
                 quiet_s: float) -> int | None:
        """Gather PARAM_VALUEs until all are in or none came for ``quiet_s``."""
        deadline = self._monotonic() + quiet_s
        while (rest := deadline - self._monotonic()) > 0:
            for m in dl.next(rest):
                if not isinstance(m, mav2.MAVLink_param_value_message):
                    continue
                p = self._param_of(dl.device, m)
                count = p.count
                if 0 <= p.index < p.count:
                    got[p.index] = p
                deadline = self._monotonic() + quiet_s
            if count is not None and len(got) >= count:
                break
        return count

    def _param_of(self, device: str, m: mav2.MAVLink_param_value_message) -> ParamValue:
        p = ParamValue(str(m.param_id), float(m.param_value), int(m.param_type),
                       int(m.param_index), int(m.param_count))
        self._param_types[(device, p.name)] = p.type
        return p

    def get_param(self, device: str, name: str, *, timeout: float = 1.0,
                  retries: int = 3) -> ParamValue:
        """One parameter by name; UnknownParam if the appliance says it has none by that
        name, NoReply if it does not answer."""
        pid = param_id(name)
        dl = self._link(device)
        texts: list[str] = []
        with dl.request_lock:
            self.wait_for(device, timeout)
            dl.drain()
            for _ in range(max(0, retries) + 1):
                self._send(dl, mav2.MAVLink_param_request_read_message(*dl.target, pid, -1))
                got = self._await_value(dl, name, timeout, texts)
                if got is not None:
                    return got
                self._raise_unknown(device, name, texts)
        why = f": {texts[-1]}" if texts else ""
        raise NoReply(f"{device}: no PARAM_VALUE for {name}{why}")

    def set_param(self, device: str, name: str, value: float, *,
                  param_type: int | None = None, timeout: float = 1.0,
                  retries: int = 3) -> ParamSetResult:
        """Set a parameter and wait for its PARAM_VALUE echo (C-cast value encoding).

        The type is the one the appliance reported (a get is made first if it is not
        known yet). A refusal echoes the old value; its STATUSTEXT is in ``text``.
        """
        if not math.isfinite(value):
            raise LinkError(f"{name}: {value!r} is not a finite number")
        ptype = param_type if param_type is not None else \
            self._param_types.get((device, name))
        if ptype is None:
            ptype = self.get_param(device, name, timeout=timeout, retries=retries).type
        pid = param_id(name)
        dl = self._link(device)
        texts: list[str] = []
        with dl.request_lock:
            dl.drain()
            for attempt in range(max(0, retries) + 1):
                self._send(dl, mav2.MAVLink_param_set_message(*dl.target, pid, float(value),
                                                              ptype))
                got = self._await_value(dl, name, timeout, texts)
                if got is None:
                    self._raise_unknown(device, name, texts)
                    continue
                accepted = got.value == float32(value)
                if not accepted:
                    self._await_any_text(dl, texts)
                return ParamSetResult(name, value, got.value, accepted,
                                      "; ".join(texts), attempt + 1)
        raise NoReply(f"{device}: no PARAM_VALUE echo for {name} after {retries + 1} sets")

    @staticmethod
    def _raise_unknown(device: str, name: str, texts: list[str]) -> None:
        why = unknown_param_text(texts, name)
        if why is not None:
            raise UnknownParam(f"{device}: {why}")

    def _await_value(self, dl: DeviceLink, name: str, timeout: float,
                     texts: list[str]) -> ParamValue | None:
        """The PARAM_VALUE for ``name``; None after ``timeout``, or as soon as the
        appliance says it has no such parameter."""
        deadline = self._monotonic() + timeout
        while (rest := deadline - self._monotonic()) > 0:
            for m in dl.next(rest):
                if dl.text(m, texts):
                    if unknown_param_text(texts, name) is not None:
                        return None
                    continue
                if isinstance(m, mav2.MAVLink_param_value_message) and \
                        str(m.param_id) == name:
                    return self._param_of(dl.device, m)
        return None

    def _await_any_text(self, dl: DeviceLink, texts: list[str]) -> None:
        deadline = self._monotonic() + REASON_GRACE_S
        while not texts and (rest := deadline - self._monotonic()) > 0:
            for m in dl.next(rest):
                dl.text(m, texts)


__all__ = ["ParamClient"]
