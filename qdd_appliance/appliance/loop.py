"""Absolute-deadline scheduling and tick statistics.

Deadlines are ``t0 + k * period`` on an injected clock, so the loop never drifts;
a tick that starts more than one period late skips the missed deadlines (no burst)
and counts them.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..clock import Clock


@dataclass(slots=True)
class LoopStats:
    ticks: int = 0
    missed: int = 0
    max_late_s: float = 0.0
    rate_hz: float = 0.0  # achieved over the last rate window
    _window_start: float = 0.0
    _window_ticks: int = 0

    def count(self, now: float, window_s: float = 1.0) -> None:
        self.ticks += 1
        self._window_ticks += 1
        span = now - self._window_start
        if span >= window_s:
            self.rate_hz = self._window_ticks / span
            self._window_start, self._window_ticks = now, 0


class DeadlineScheduler:
    def __init__(self, clock: Clock, rate_hz: float) -> None:
        self.clock = clock
        self.period = 1.0 / rate_hz
        self.stats = LoopStats()
        self._next = clock.now() + self.period
        self.stats._window_start = clock.now()

    def wait(self) -> float:
        """Sleep until the next deadline; returns the time the tick starts."""
        self.clock.sleep_until(self._next)
        now = self.clock.now()
        late = now - self._next
        if late > self.stats.max_late_s:
            self.stats.max_late_s = late
        if late >= self.period:
            skipped = int(late / self.period)
            self.stats.missed += skipped
            self._next += (skipped + 1) * self.period
        else:
            self._next += self.period
        self.stats.count(now)
        return now
