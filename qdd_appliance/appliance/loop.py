"""Absolute-deadline scheduling and tick statistics.

Deadlines are ``t0 + k * period`` on an injected clock, so the loop never drifts;
a tick that starts more than one period late skips the missed deadlines (no burst)
and counts them.

Waiting awake: in real time the scheduler sleeps until :data:`SPIN_SHARE` of the period
before the deadline, and waits the rest awake (a busy wait on the clock). A core that
wakes from sleep runs the next tick up to twice as slowly (its caches and, on a virtual
machine, its L1 flushed; on a Pi its clock lowered by the governor): measured on this
project's 2-core test host, the control path's p99 was 167-209 us with 60 % of the
period awake and 99-144 us with 75 % (docs/benchmarks.md). Every period still sleeps at
least :data:`MIN_IDLE_SHARE` of itself (a tick that ran long shortens the awake part,
not the sleep), so a SCHED_FIFO loop stays inside the kernel's real-time throttling
(``sched_rt_runtime_us``, 95 % of each second): a loop that never slept met its 50 ms
pause (at 85 % awake here, 0.8 % of deadlines missed). On the device, the loop's core is
best reserved (``isolcpus``).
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

    def begin(self, now: float) -> None:
        """The first rate window starts ``now``."""
        self._window_start, self._window_ticks = now, 0

    def count(self, now: float, window_s: float = 1.0) -> None:
        self.ticks += 1
        self._window_ticks += 1
        span = now - self._window_start
        if span >= window_s:
            self.rate_hz = self._window_ticks / span
            self._window_start, self._window_ticks = now, 0


#: the share of each period the real-time loop waits awake, before its deadline
SPIN_SHARE = 0.75
#: the share of each period it sleeps at least (the kernel's real-time throttling)
MIN_IDLE_SHARE = 0.1


class DeadlineScheduler:
    def __init__(self, clock: Clock, rate_hz: float, *, spin_share: float = 0.0) -> None:
        """``spin_share``: the share of the period to wait awake (the module); 0 in
        simulated time, where the clock does not move by itself."""
        self.clock = clock
        self.period = 1.0 / rate_hz
        self._spin_s = spin_share * self.period if not clock.simulated else 0.0
        self._idle_s = MIN_IDLE_SHARE * self.period
        self.stats = LoopStats()
        self._next = clock.now() + self.period
        self.stats.begin(clock.now())

    def wait(self) -> float:
        """Sleep until the next deadline; returns the time the tick starts."""
        clock, deadline = self.clock, self._next
        if self._spin_s > 0.0:
            left = deadline - clock.now()
            if left > self._spin_s + self._idle_s:
                clock.sleep_until(deadline - self._spin_s)
            elif left > self._idle_s:
                clock.sleep_until(clock.now() + self._idle_s)
            now = clock.now()
            while now < deadline:
                now = clock.now()
        else:
            clock.sleep_until(deadline)
            now = clock.now()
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
