"""The hand-off from the control loop to zenoh: a bounded outbox and its publisher thread.

The control loop calls :meth:`Outbox.offer` with a key and an encoded MAVLink
frame. ``offer`` never calls zenoh and never waits for I/O: it takes one
uncontended lock for an O(1) append and returns. When the buffer is full the
*offered* frame is refused (drop-newest) and counted, per key and in total,
and ``offer`` returns False. Refusing the new frame rather than evicting the
oldest keeps frames already queued (a fault event, a COMMAND_ACK) from being
pushed out silently by a burst of telemetry, and tells the caller exactly
which frame was lost. Keep ``capacity`` small so a stalled link does not
leave a long backlog of stale telemetry.

A publisher thread (:meth:`Outbox.start`, :meth:`Outbox.stop`, or ``with``)
waits on a condition, drains the buffer in order and publishes through zenoh
publishers declared once per key and cached. The quality of service comes from
the key (:func:`qos_for_key`): telemetry is best effort (congestion control
DROP, priority DATA); events and acks are reliable (BLOCK, INTERACTIVE_HIGH,
express), and events are kept in a cache of ``events_history`` samples for late
joiners (a zenoh advanced publisher; the session needs timestamping).

:meth:`Outbox.stats` returns a consistent snapshot of the counters from any
thread. Stop the outbox before closing its session.
"""

from __future__ import annotations

import contextlib
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol

import zenoh
import zenoh.ext

from ..errors import ConfigError
from .keys import JSON_ENCODING, MAVLINK_ENCODING, key_kind


class _Sink(Protocol):
    """What the outbox needs of a zenoh (advanced) publisher."""

    def put(self, payload: bytes) -> object: ...

    def undeclare(self) -> object: ...


@dataclass(frozen=True)
class Qos:
    """How frames on one key are published."""

    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool = False
    #: > 0: keep this many samples for late joiners (advanced publisher cache).
    history: int = 0


TELEMETRY_QOS = Qos(zenoh.CongestionControl.DROP, zenoh.Priority.DATA)
RELIABLE_QOS = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH,
                   express=True)


def qos_for_key(key: str, *, events_history: int = 16) -> Qos:
    """Telemetry (and keys outside ours) best effort; events, acks and commands reliable."""
    kind = key_kind(key)
    if kind == "events":
        return Qos(RELIABLE_QOS.congestion_control, RELIABLE_QOS.priority,
                   RELIABLE_QOS.express, history=events_history)
    if kind in ("ack", "cmd", "arm"):
        return RELIABLE_QOS
    return TELEMETRY_QOS


@dataclass(frozen=True)
class OutboxStats:
    """A snapshot of the outbox counters.

    ``offered == published + dropped + publish_errors + pending + abandoned``:
    ``dropped`` were refused by a full buffer, ``publish_errors`` failed in zenoh,
    ``abandoned`` were still queued when the thread stopped.
    """

    offered: int
    published: int
    dropped: int
    publish_errors: int
    pending: int
    abandoned: int
    dropped_by_key: dict[str, int] = field(default_factory=dict)


class Outbox:
    """A bounded, drop-on-full queue of ``(key, frame)`` drained by a publisher thread."""

    def __init__(self, session: zenoh.Session, *, capacity: int = 256,
                 qos: Callable[[str], Qos] = qos_for_key,
                 encoding: str = MAVLINK_ENCODING) -> None:
        if capacity < 1:
            raise ConfigError(f"capacity must be at least 1, not {capacity}",
                              key="link.outbox_capacity")
        self.capacity = capacity
        self._session = session
        self._qos = qos
        self._encoding = zenoh.Encoding(encoding)
        self._json = zenoh.Encoding(JSON_ENCODING)  # the arm's keys carry JSON
        self._buf: deque[tuple[str, bytes]] = deque()
        self._cond = threading.Condition(threading.Lock())
        self._stopping = False
        self._thread: threading.Thread | None = None
        self._publishers: dict[str, _Sink] = {}
        self._offered = self._published = self._dropped = 0
        self._errors = self._in_hand = self._abandoned = 0
        self._dropped_by_key: dict[str, int] = {}

    # -- producer side (any thread; the control loop) ----------------------

    def offer(self, key: str, payload: bytes) -> bool:
        """Queue a frame for ``key``; False (and counted) when the buffer is full."""
        with self._cond:
            self._offered += 1
            if len(self._buf) >= self.capacity:
                self._dropped += 1
                self._dropped_by_key[key] = self._dropped_by_key.get(key, 0) + 1
                return False
            self._buf.append((key, payload))
            self._cond.notify()
            return True

    def stats(self) -> OutboxStats:
        with self._cond:
            return OutboxStats(self._offered, self._published, self._dropped, self._errors,
                               len(self._buf) + self._in_hand, self._abandoned,
                               dict(self._dropped_by_key))

    # -- publisher thread --------------------------------------------------

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("the outbox was already started")
        self._thread = threading.Thread(target=self._run, name="qdd-link-outbox", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> bool:
        """Stop the thread after the frame it is publishing; True if it ended in time.

        Frames still queued are counted as ``abandoned``; publishers are undeclared.
        """
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def __enter__(self) -> Outbox:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None,
                 exc: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            while (item := self._next()) is not None:
                ok = self._publish(*item)
                with self._cond:
                    self._in_hand = 0
                    if ok:
                        self._published += 1
                    else:
                        self._errors += 1
        finally:
            with self._cond:
                self._abandoned += len(self._buf)
                self._buf.clear()
            self._undeclare_all()

    def _next(self) -> tuple[str, bytes] | None:
        with self._cond:
            while not self._buf and not self._stopping:
                self._cond.wait()
            if self._stopping:
                return None
            self._in_hand = 1
            return self._buf.popleft()

    def _publish(self, key: str, payload: bytes) -> bool:
        try:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = self._declare(key)
            pub.put(payload)
        except (zenoh.ZError, TypeError, ValueError):  # counted; the thread carries on
            return False
        return True

    def _declare(self, key: str) -> _Sink:
        q = self._qos(key)
        encoding = self._json if key_kind(key) == "arm" else self._encoding
        if q.history > 0:
            sink: _Sink = zenoh.ext.declare_advanced_publisher(
                self._session, key, encoding=encoding,
                congestion_control=q.congestion_control, priority=q.priority,
                express=q.express, cache=zenoh.ext.CacheConfig(max_samples=q.history),
                publisher_detection=True)
        else:
            sink = self._session.declare_publisher(
                key, encoding=encoding, congestion_control=q.congestion_control,
                priority=q.priority, express=q.express)
        return sink

    def _undeclare_all(self) -> None:
        for pub in self._publishers.values():
            with contextlib.suppress(zenoh.ZError):
                pub.undeclare()
        self._publishers.clear()
