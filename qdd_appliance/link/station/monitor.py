"""Watching appliances from afar: their telemetry, events and replies, decoded.

:class:`Monitor` subscribes to the key space of one or more devices (or of all,
``*``) in an operator's zenoh session:

- ``qdd/<dev>/telemetry/**``: every telemetry message;
- ``qdd/<dev>/events``: QDD_EVENT and STATUSTEXT, through a zenoh advanced
  subscriber that asks the appliance's publisher cache for its history, so a
  monitor that joins (or reconnects) late gets the events it missed;
- ``qdd/<dev>/ack`` (optional): the replies to every operator's requests.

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
import queue
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol

import zenoh
import zenoh.ext

from ...errors import LinkError
from .. import keys
from ..frames import LinkCounters, MavCodec, Message

#: The source ids the monitor's own (parse-only) codecs carry; never sent.
_PARSE_ONLY_IDS = (255, 190)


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


class Monitor:
    """Decoded messages from ``devices`` (empty: every device), in arrival order.

    Use as a context manager, or call :meth:`close` before closing the session.
    """

    def __init__(self, session: zenoh.Session, devices: Sequence[str] = (), *,
                 history: bool = True, acks: bool = False, capacity: int = 8192,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        if capacity < 1:
            raise LinkError(f"monitor capacity must be at least 1, not {capacity}")
        names = [keys.validate_device(d) for d in devices] or ["*"]
        self._monotonic = monotonic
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
            self._pending.extend(self._decode(key, payload, t))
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
        return [Received(device, kind, key, m, t) for m in codec.parse(payload)]

    def stats(self) -> MonitorStats:
        counters = [c.counters for c in self._codecs.values()] or [LinkCounters()]
        with self._lock:
            frames, dropped = self._frames, self._dropped
        return MonitorStats(frames, dropped, self._messages,
                            sum(c.rejected() for c in counters))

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


__all__ = ["Monitor", "MonitorStats", "Received"]
