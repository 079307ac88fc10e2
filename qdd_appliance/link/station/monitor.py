"""Watching appliances from afar: their telemetry, events and replies, decoded.

:class:`Monitor` subscribes to the key space of one or more devices (or of all,
``*``) in an operator's zenoh session:

- ``qdd/<dev>/telemetry/**``: every telemetry message;
- ``qdd/<dev>/events``: QDD_EVENT and STATUSTEXT, through a zenoh advanced
  subscriber that asks the appliance's publisher cache for its history, so a
  monitor that joins (or reconnects) late gets the events it missed;
- ``qdd/<dev>/ack`` (optional): the replies to every operator's requests.

Events are never lost to a monitor that was away: on the first message of a device,
and whenever a QDD_EVENT's ``seq`` jumps, the monitor asks the appliance's event log
(``qdd/<dev>/eventlog?since=N``, :mod:`~qdd_appliance.link.statequery`) for what it
missed and delivers it first, marked :attr:`Received.recovered`; duplicates (an event
live, from the history and from the log) are delivered once (:mod:`.eventseqs`).
``since`` (per device) is what a returning operator already has; ``say`` is told of
every recovery ("recovered N events ...").

zenoh callbacks only stamp the receive time and queue the raw frame (bounded;
a full queue drops the newest and counts it); the consumer decodes with stock
pymavlink and the project dialect (:class:`~qdd_appliance.link.frames.MavCodec`,
one per device; its ``seq`` loss count is not reported, as zenoh's priorities
reorder frames across keys). Incoming signatures are not checked: signing
authenticates commands to the appliance, and replayed history would be refused as
too old.
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from types import TracebackType
from typing import Protocol

import zenoh
import zenoh.ext

from ...errors import LinkError
from .. import keys
from ..dialect import qdd as mav2
from ..frames import LinkCounters, MavCodec, Message
from .eventseqs import EventSeqs

#: The source ids the monitor's own (parse-only) codecs carry; never sent.
_PARSE_ONLY_IDS = (255, 190)
RECOVERY_TIMEOUT_S = 2.0  # an event-log query waits this long for the appliance (wall s)


class _Declared(Protocol):
    def undeclare(self) -> object: ...


@dataclass(frozen=True, slots=True)
class Received:
    """One decoded message: from which device, on which part of its key space, when."""

    device: str
    kind: keys.KeyKind
    key: str
    msg: Message
    t: float  # monotonic receive time (s)
    recovered: bool = False  # from the appliance's event log: missed while away
    #: the estimated one-way link delay when it arrived (half the event-log query's
    #: round trip; NaN before one was made)
    delay_s: float = math.nan

    @property
    def name(self) -> str:
        """The MAVLink message name, e.g. ``HEARTBEAT``."""
        return str(self.msg.get_type())


@dataclass(frozen=True)
class MonitorStats:
    """Frames queued, dropped by a full queue, decoded into messages, and the codecs' counts."""

    frames: int
    queue_dropped: int
    messages: int
    rejected: int  # frames the codecs refused (bad CRC, unknown id, ...)
    recovered: int = 0  # events filled in from the appliance's event log
    duplicates: int = 0  # events delivered already, dropped


class Monitor:
    """Decoded messages from ``devices`` (empty: every device), in arrival order.

    Use as a context manager, or call :meth:`close` before closing the session.
    """

    def __init__(self, session: zenoh.Session, devices: Sequence[str] = (), *,
                 history: bool = True, acks: bool = False, capacity: int = 8192,
                 monotonic: Callable[[], float] = time.monotonic,
                 since: Mapping[str, int] | int | None = None,
                 say: Callable[[str], None] = lambda _: None,
                 query_timeout_s: float = RECOVERY_TIMEOUT_S) -> None:
        if capacity < 1:
            raise LinkError(f"monitor capacity must be at least 1, not {capacity}")
        names = [keys.validate_device(d) for d in devices] or ["*"]
        self._monotonic = monotonic
        self._session, self._history, self._say = session, history, say
        self._query_timeout_s = query_timeout_s
        self._seqs = EventSeqs(since)
        self._joined: set[str] = set()
        self._delay: dict[str, float] = {}  # device -> estimated one-way delay (s)
        self.recovered = self.duplicates = 0
        self._queue: queue.Queue[tuple[str, bytes, float]] = queue.Queue(capacity)
        self._codecs: dict[str, MavCodec] = {}
        self._lock = threading.Lock()  # the counters below are bumped on zenoh threads
        self._frames = self._dropped = self._messages = 0
        self._pending: list[Received] = []
        self._subs: list[_Declared] = []
        self._closed = False
        try:
            for dev in names:
                self._declare(session, dev, history=history, acks=acks)
        except zenoh.ZError as exc:
            self.close()
            raise LinkError(f"cannot subscribe to {names}: {exc}") from exc

    def _declare(self, session: zenoh.Session, dev: str, *, history: bool, acks: bool) -> None:
        prefix = f"{keys.ROOT}/{dev}"
        self._subs.append(session.declare_subscriber(keys.telemetry_monitor(dev), self._on))
        if history:
            self._subs.append(zenoh.ext.declare_advanced_subscriber(
                session, f"{prefix}/events", self._on,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
                subscriber_detection=True))
        else:
            self._subs.append(session.declare_subscriber(f"{prefix}/events", self._on))
        if acks:
            self._subs.append(session.declare_subscriber(f"{prefix}/ack", self._on))

    def _on(self, sample: zenoh.Sample) -> None:  # a zenoh thread: queue, never block
        item = (str(sample.key_expr), sample.payload.to_bytes(), self._monotonic())
        try:
            self._queue.put_nowait(item)
            ok = True
        except queue.Full:
            ok = False
        with self._lock:
            if ok:
                self._frames += 1
            else:
                self._dropped += 1

    # -- the consumer side (one thread)

    def get(self, timeout: float | None = None) -> Received | None:
        """The next message, waiting up to ``timeout`` seconds (None: forever); None if none."""
        deadline = None if timeout is None else self._monotonic() + timeout
        while not self._pending:
            rest = None if deadline is None else max(0.0, deadline - self._monotonic())
            try:
                key, payload, t = self._queue.get(timeout=rest)
            except queue.Empty:
                return None
            self._pending.extend(self._deliverable(self._decode(key, payload, t)))
        self._messages += 1
        return self._pending.pop(0)

    def __iter__(self) -> Iterator[Received]:
        """Messages until :meth:`close` (polls every 0.2 s for it)."""
        while not self._closed:
            got = self.get(0.2)
            if got is not None:
                yield got

    def _decode(self, key: str, payload: bytes, t: float) -> list[Received]:
        kind = keys.key_kind(key)
        if kind is None:
            return []
        device = key.split("/")[1]
        codec = self._codecs.get(device)
        if codec is None:
            codec = self._codecs[device] = MavCodec(*_PARSE_ONLY_IDS)
        delay = self._delay.get(device, math.nan)
        return [Received(device, kind, key, m, t, delay_s=delay) for m in codec.parse(payload)]

    def _deliverable(self, got: list[Received]) -> list[Received]:
        """``got`` without duplicate events, after what the event log fills in before it."""
        out: list[Received] = []
        for r in got:
            if r.device not in self._joined:
                self._joined.add(r.device)
                if self._history:
                    out.extend(self._recover(r.device, "missed before this monitor joined"))
            if r.name != "QDD_EVENT":
                out.append(r)
                continue
            seq = _seq(r)
            if seq == 1 and getattr(r.msg, "from_state", -1) == mav2.QDD_STATE_BOOT:  # anew
                self._seqs.restart(r.device)
            elif self._history and self._seqs.is_gap(r.device, seq):
                out.extend(self._recover(r.device, "missed in a gap", before=seq))
            if self._seqs.deliver(r.device, seq):
                out.append(r)
            else:
                self.duplicates += 1
        return out

    def _recover(self, device: str, why: str, before: int | None = None) -> list[Received]:
        """The events after the highest delivered, from the appliance's event log."""
        since = self._seqs.high(device)
        log = keys.device_keys(device).query("eventlog")
        asked = self._monotonic()
        frames: list[tuple[str, bytes]] = []
        try:
            for rep in self._session.get(f"{log}?since={since}",
                                         timeout=self._query_timeout_s):
                if rep.ok is not None:
                    frames.append((str(rep.ok.key_expr), rep.ok.payload.to_bytes()))
                if len(frames) == 1:  # the first reply: one round trip
                    self._delay[device] = (self._monotonic() - asked) / 2.0
        except zenoh.ZError:
            return []
        now = self._monotonic()
        out = [replace(r, kind="events", recovered=True) for key, payload in frames
               for r in self._decode(key, payload, now) if r.name == "QDD_EVENT"
               and (before is None or _seq(r) < before)]
        out = [r for r in sorted(out, key=lambda r: _seq(r))
               if self._seqs.deliver(device, _seq(r))]
        if out:
            self.recovered += len(out)
            first, last = _seq(out[0]), _seq(out[-1])
            self._say(f"{device}: recovered {len(out)} event{'s' if len(out) > 1 else ''} "
                      f"(seq {first}..{last}) {why}")
        return out

    def stats(self) -> MonitorStats:
        counters = [c.counters for c in self._codecs.values()] or [LinkCounters()]
        with self._lock:
            frames, dropped = self._frames, self._dropped
        return MonitorStats(frames, dropped, self._messages,
                            sum(c.rejected() for c in counters), self.recovered,
                            self.duplicates)

    def close(self) -> None:
        """Undeclare every subscriber; do it before closing the session (zenoh's close
        hangs while an advanced subscriber with a callback is declared)."""
        self._closed = True
        subs, self._subs = self._subs, []
        for sub in reversed(subs):
            with contextlib.suppress(zenoh.ZError):
                sub.undeclare()

    def __enter__(self) -> Monitor:
        return self

    def __exit__(self, exc_type: type[BaseException] | None,
                 exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _seq(r: Received) -> int:
    return int(getattr(r.msg, "seq", 0))


__all__ = ["Monitor", "MonitorStats", "Received"]
