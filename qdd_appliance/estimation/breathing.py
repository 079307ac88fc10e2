"""The breathing cycle's phase, from the surface's estimated velocity (issue 17's
breathing-synchronised force profile).

Phase 0 is the surface nearest the probe's home end (its velocity along the probe's
axis, positive toward the patient, crosses from negative to positive), pi farthest.
The estimator's surface velocity is noisy and also carries the probe's own motion
when the force changes, so it is low-passed first (``tau_s``; the lag this adds at the
tracked period is taken back out of the phase), a crossing counts only after the
low-passed velocity has been below ``-hysteresis`` and at least ``refractory`` of a
period after the last one, and the period is the median of the last ``cycles`` cycles
between ``min_period_s`` and ``max_period_s``. Between crossings the phase runs on at
that period; before two crossings, or when the last is older than two periods
(breathing stopped, contact lost), it is NaN. Time is passed in.
"""

from __future__ import annotations

import math
import statistics
from collections import deque


class BreathingPhase:
    def __init__(self, *, tau_s: float = 0.25, hysteresis_m_s: float = 0.004,
                 cycles: int = 3, min_period_s: float = 2.0, max_period_s: float = 12.0,
                 refractory: float = 0.6) -> None:
        self.tau_s, self.hysteresis_m_s = tau_s, hysteresis_m_s
        self.min_period_s, self.max_period_s = min_period_s, max_period_s
        self.refractory = refractory
        self._periods: deque[float] = deque(maxlen=cycles)
        self._armed = False
        self._v = 0.0
        self._t = math.nan
        self._last = math.nan  # time of the last crossing
        self.period_s = math.nan

    def update(self, t: float, surface_velocity_m_s: float) -> float:
        """Feed one estimate; the phase now (rad, in [0, 2 pi)), or NaN if unknown."""
        dt = 0.0 if math.isnan(self._t) else max(0.0, t - self._t)
        self._t = t
        if math.isfinite(surface_velocity_m_s):
            self._v += (surface_velocity_m_s - self._v) * dt / (self.tau_s + dt)
        v = self._v
        if v < -self.hysteresis_m_s:
            self._armed = True
        elif self._armed and v > 0.0:
            self._armed = False
            self._crossing(t)
        return self.phase(t)

    def _crossing(self, t: float) -> None:
        last, p = self._last, self.period_s
        guard = self.refractory * (p if math.isfinite(p) else self.min_period_s)
        if math.isfinite(last) and t - last < guard:
            return  # noise about zero, not a new cycle
        if math.isfinite(last) and self.min_period_s <= t - last <= self.max_period_s:
            self._periods.append(t - last)
            self.period_s = statistics.median(self._periods)
        self._last = t

    def phase(self, t: float) -> float:
        p, last = self.period_s, self._last
        if math.isnan(p) or math.isnan(last) or t - last > 2.0 * p:
            return math.nan
        lag = math.atan(2.0 * math.pi * self.tau_s / p)  # the low-pass's, at this period
        return (2.0 * math.pi * (t - last) / p + lag) % (2.0 * math.pi)


__all__ = ["BreathingPhase"]
