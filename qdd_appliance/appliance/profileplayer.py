"""Playing a force profile in contact (control/forceprofile.py; issue 17).

The player starts its clock at the first tick in contact after it was loaded (at once
if the probe already holds force), feeds the breathing tracker every tick, and gives
the setpoint, never above the limit less its margin as it is now (the profile was
checked against the bounds when it was loaded; a limit lowered since still wins).
After the profile's end its last force holds (:attr:`done`).
"""

from __future__ import annotations

import math

from ..control.forceprofile import ForceProfile
from ..estimation.breathing import BreathingPhase
from ..estimation.kalman import Estimate


class ProfilePlayer:
    __slots__ = ("done", "phase", "profile", "t0")

    def __init__(self, profile: ForceProfile) -> None:
        self.profile = profile
        self.phase = BreathingPhase()
        self.t0 = math.nan
        self.done = False

    def setpoint(self, now: float, est: Estimate, top_n: float) -> float:
        if math.isnan(self.t0):
            self.t0 = now
        phase = self.phase.update(now, est.surface_velocity_m_s)
        t = now - self.t0
        if t >= self.profile.duration_s:
            self.done = True
        return min(self.profile.at(t, phase), top_n)


__all__ = ["ProfilePlayer"]
