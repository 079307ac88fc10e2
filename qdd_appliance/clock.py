"""Clocks, injected everywhere time is needed: real monotonic time, or lockstep.

In lockstep the same control code runs against simulated time: ``sleep_until``
advances the clock and lets the registered participants (the plant) catch up,
so a run is deterministic for a seed and runs as fast as the CPU allows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    #: True when time is simulated (lockstep): no deadline depends on the host's speed
    simulated: bool

    def now(self) -> float: ...

    def sleep_until(self, deadline: float) -> None: ...


class MonotonicClock:
    """Real time (``time.monotonic``)."""

    simulated = False

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline: float) -> None:
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)


class LockstepClock:
    """Simulated time: ``sleep_until`` jumps to the deadline and runs the hooks."""

    simulated = True

    def __init__(self, start: float = 0.0) -> None:
        self._t = start
        self._hooks: list[Callable[[float], None]] = []

    def add_hook(self, hook: Callable[[float], None]) -> None:
        """``hook(t)`` is called each time simulated time advances to ``t``."""
        self._hooks.append(hook)

    def now(self) -> float:
        return self._t

    def sleep_until(self, deadline: float) -> None:
        if deadline > self._t:
            self._t = deadline
        for hook in self._hooks:
            hook(self._t)

    def advance(self, dt: float) -> None:
        self.sleep_until(self._t + dt)
