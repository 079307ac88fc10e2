"""A smooth estimate of how fast the tissue surface moves.

While the probe holds a steady force, it moves with the surface, so the motor's
speed is the surface's speed. The tracker low-passes the reported speed (second
order, ``bandwidth_hz``) and adds a first-order lead to undo the filter's lag
on slow motion such as breathing. The result is smooth, with a bandwidth far
below the belt mode, so a controller can feed it forward without coupling into
the fast dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(slots=True)
class MotionTracker:
    bandwidth_hz: float = 4.0
    lead: float = 1.0  # fraction of the filters' lag led back out (0: none)
    _v1: float = 0.0
    _v2: float = 0.0
    _a: float = 0.0
    started: bool = False
    _tau_of: float = math.nan  # the bandwidth _tau was computed for (every tick: once)
    _tau: float = math.nan

    @property
    def tau(self) -> float:
        if self.bandwidth_hz != self._tau_of:
            self._tau_of = bw = self.bandwidth_hz
            self._tau = 1.0 / (2 * math.pi * bw)
        return self._tau

    def update(self, velocity_m_s: float, dt: float) -> float:
        if not math.isfinite(velocity_m_s) or dt <= 0:
            return self.velocity
        if not self.started:
            self._v1 = self._v2 = velocity_m_s
            self.started = True
        tau = self.tau
        k = dt / (tau + dt)
        self._v1 += (velocity_m_s - self._v1) * k
        prev = self._v2
        self._v2 += (self._v1 - self._v2) * k
        self._a += ((self._v2 - prev) / dt - self._a) * k
        return self._v2 + self.lead * 2.0 * tau * self._a  # (the velocity property)

    @property
    def velocity(self) -> float:
        """Filtered speed with the two poles' lag (2 tau) led back out."""
        return self._v2 + self.lead * 2.0 * self.tau * self._a
