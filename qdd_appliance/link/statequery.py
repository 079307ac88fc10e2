"""What a late or returning operator can ask at any time: :class:`StateQueries`.

Two zenoh queryables, answered on the link service's thread (their queries wait in
zenoh's FIFO channel; :meth:`StateQueries.serve` takes at most ``SERVE_QUERIES`` per
cycle, so a flood of queries cannot stall the link):

- ``qdd/<dev>/state``: one JSON object (``application/json``): the state and MAV_STATE,
  armed, the latest force, setpoint, position and temperature with their loop time,
  the limits (``safety.*``), the last fault (the last event into FAULT), the last
  event's seq, the link's own view (ok, operators), the force profile playing (null,
  or its id, name, segment, time into it, segment count and duration; as
  QDD_PROBE_STATE's ``profile_*``), the travel centring (``enabled``, ``active``: an
  episode open, ``last``: the last request, null before one) and the parameter table by MAVLink id
  (``SAF_FORCE_LIM``, ...).
- ``qdd/<dev>/eventlog``: the logged QDD_EVENTs (the latest ``link.event_log``) as
  MAVLink frames of our stream, ``EVENTS_PER_REPLY`` to a reply; ``?since=N`` gives
  those after seq N. A ``since`` that is not a whole number is answered with an error
  naming it.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Iterator
from typing import Any

import zenoh

from .attached import AttachedAppliance
from .feed import TelemetryFeed
from .params import ParamTable
from .publisher import Publisher
from .telemetry import profile_progress

SERVE_QUERIES = 16  # queries answered per service cycle
EVENTS_PER_REPLY = 64
JSON_ENCODING = "application/json"


def _num(v: float) -> float | None:
    return None if not math.isfinite(v) else round(v, 4)


def _profile(app: AttachedAppliance, feed: TelemetryFeed) -> dict[str, Any] | None:
    player, snap = app.force_profile, app.snapshot
    if player is None:
        return None
    pid, segment, into = profile_progress(player, snap.t if snap else math.nan,
                                          feed.played.id_of)
    prof = player.profile
    return {"id": pid, "name": prof.name, "segment": segment, "segment_t_s": _num(into),
            "segments": len(prof.segments), "duration_s": _num(prof.duration_s)}


def _centring(app: AttachedAppliance, t0: float) -> dict[str, Any]:
    watch = app.centring
    if watch is None:
        return {"enabled": False, "active": False, "last": None}
    last = watch.last  # the loop's thread replaces it whole: read it once
    return {"enabled": True, "active": watch.active, "last": None if last is None else {
        "seq": last.seq, "t_s": _num(last.t - t0), "distance_m": _num(last.distance_m),
        "urgency": last.urgency, "position_m": _num(last.position_m),
        "travel_m": _num(last.travel_m)}}


def state_document(app: AttachedAppliance, feed: TelemetryFeed, table: ParamTable | None,
                   *, device: str, link_ok: bool, operators: tuple[str, ...]) -> dict[str, Any]:
    """The JSON of ``qdd/<dev>/state`` (NaN and infinities are null)."""
    m, snap, params = app.machine, app.snapshot, app.parameters()
    fault = feed.last_fault
    last = feed.log[-1].seq if feed.log else 0
    return {
        "device": device, "state": m.state.name, "state_value": int(m.state),
        "mav_state": m.mav_state, "armed": m.energised,
        "t_s": _num(snap.t - feed.t0) if snap else None,
        "force_n": _num(snap.force_n) if snap else None,
        "setpoint_n": _num(snap.setpoint_n) if snap else None,
        "position_mm": _num(snap.position_mm) if snap else None,
        "temperature_c": _num(snap.temperature_c) if snap else None,
        "limits": {k: _num(v) for k, v in sorted(params.items()) if k.startswith("safety.")},
        "last_fault": None if fault is None else {
            "seq": fault.seq + 1, "t_s": _num(fault.t - feed.t0), "cause": fault.cause,
            "faults": fault.faults},
        "last_event_seq": last, "link_ok": link_ok, "operators": list(operators),
        "profile": _profile(app, feed), "centring": _centring(app, feed.t0),
        "parameters": {} if table is None else {
            e.param_id: _num(params.get(e.key, math.nan)) for e in table.entries},
    }


class StateQueries:
    """The two queryables of one device; declared on ``session``, undeclared by
    :meth:`undeclare` (before the session closes)."""

    def __init__(self, session: zenoh.Session, state_key: str, log_key: str) -> None:
        self.state_key, self.log_key = state_key, log_key
        self.answered = self.refused = 0
        self._state = session.declare_queryable(state_key)
        try:
            self._log = session.declare_queryable(log_key)
        except zenoh.ZError:
            self._state.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub
            raise

    def undeclare(self) -> None:
        for q in (self._log, self._state):
            with contextlib.suppress(zenoh.ZError):
                q.undeclare()  # type: ignore[no-untyped-call]  # zenoh stub

    def serve(self, pub: Publisher, feed: TelemetryFeed,
              document: Callable[[], dict[str, Any]]) -> None:
        """Answer what is waiting (up to SERVE_QUERIES of each)."""
        for query in _waiting(self._state):
            with query:
                text = json.dumps(document(), allow_nan=False)
                query.reply(self.state_key, text, encoding=zenoh.Encoding(JSON_ENCODING))
                self.answered += 1
        for query in _waiting(self._log):
            with query:
                self._answer_log(query, pub, feed)

    def _answer_log(self, query: zenoh.Query, pub: Publisher, feed: TelemetryFeed) -> None:
        raw = query.parameters.get("since", "0") or "0"
        try:
            since = int(raw)
        except ValueError:
            self.refused += 1
            query.reply_err(f"since={raw!r} is not a whole number (an event seq)")
            return
        frames = [f for msg in list(feed.log) if msg.seq > since
                  and (f := pub.pack(msg)) is not None]
        for i in range(0, len(frames), EVENTS_PER_REPLY):
            query.reply(self.log_key, b"".join(frames[i:i + EVENTS_PER_REPLY]))
        self.answered += 1


def _waiting(queryable: zenoh.Queryable[Any]) -> Iterator[zenoh.Query]:
    for _ in range(SERVE_QUERIES):
        query = queryable.try_recv()
        if query is None:
            return
        yield query


__all__ = ["EVENTS_PER_REPLY", "SERVE_QUERIES", "StateQueries", "state_document"]
