"""systemd supervision of a run: READY=1, WATCHDOG=1, STATUS= from the control loop.

:class:`Heartbeat` is an observer the loop calls once per tick (``on_tick``, on
the loop's own thread; nothing here runs on another thread). It sends

- ``READY=1`` (and a first ``STATUS=``) on the first healthy tick: the loop runs
  and the motor has answered;
- ``WATCHDOG=1`` at most every :meth:`Notifier.watchdog_interval` seconds, and
  only while the loop is healthy: running, and the motor's last status younger
  than ``safety.status_timeout_periods``. A stalled loop stops pinging, and
  systemd's watchdog takes over. A loop that holds a latched FAULT for an operator
  to reset (a linked appliance) keeps pinging whatever the motor says: the loop is
  alive and at zero current, and a watchdog restart would forget the latch;
- ``STATUS=`` with the status line every ``status_every_s``.

The rate limits use real monotonic time (the watchdog is real time, even when the
loop runs in lockstep). With an inert notifier (no NOTIFY_SOCKET) it does nothing.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from ..appliance.core import Appliance
from ..safety.states import State
from .sdnotify import Notifier

HEALTHY_STATES = frozenset({State.STANDBY, State.ARMED, State.IN_CONTACT, State.RELEASING})


class Heartbeat:
    def __init__(self, notifier: Notifier, *, status_every_s: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.notifier = notifier
        self.status_every_s = status_every_s
        self.ready_sent = False
        self.pings = 0
        self._clock = clock
        self._interval = notifier.watchdog_interval()
        self._last_ping = -math.inf
        self._last_status = -math.inf
        self._app: Appliance | None = None

    def attach(self, app: Appliance) -> None:
        self._app = app

    def healthy(self) -> bool:
        app = self._app
        if app is None:
            return False
        if app.state is State.FAULT:
            return not app.exit_on_fault  # held for a reset: alive; else it is ending
        if app.state not in HEALTHY_STATES or app.motor.last_status is None:
            return False
        return app.motor.status_age() <= app.interlocks.status_timeout_s

    def on_tick(self, now: float) -> None:
        """Called by the control loop after each tick."""
        if not self.notifier.enabled or not self.healthy():
            return
        t = self._clock()
        if not self.ready_sent:
            self.notifier.ready()
            self.ready_sent = True
        if self._interval is not None and t - self._last_ping >= self._interval:
            self.notifier.watchdog()
            self._last_ping = t
            self.pings += 1
        if t - self._last_status >= self.status_every_s:
            self._last_status = t
            snap = self._app.snapshot if self._app is not None else None
            self.notifier.status(snap.line() if snap is not None else "running")

    def flush(self) -> None:
        """Nothing to do off the loop (an observer's main-thread hook)."""

    def stopping(self, reason: str) -> None:
        """At exit, from the main thread: the final status, then STOPPING=1."""
        if self.notifier.enabled:
            self.notifier.status(f"stopped: {reason}" if reason else "stopped")
            self.notifier.stopping()


__all__ = ["HEALTHY_STATES", "Heartbeat"]
