"""``qdd bench force --profile FILE``: how well the appliance tracks a force profile
(issue 17), in lockstep on the plant.

The profile is loaded in STANDBY (refused, with the reasons, if it breaks a bound),
the appliance arms itself and the profile plays from contact; the surface is still, or
breathes (the paper's 9.9 mm at 14.6 cycles/min) when the profile has a breathing
segment or ``breathing`` is asked. Each control tick records the profile's setpoint and
the plant's true contact force; the figures are the true force's error against the
setpoint over the profile's length from 0.5 s after contact (the contact transient is
not tracking; a profile starts by holding), a fixed lag of the controller counted as
error.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from typing import Any

from ..app.rig import configured_rig
from ..config.app import AppConfig
from ..config.profilefile import profile_problems
from ..control.forceprofile import Breathing as BreathingSegment
from ..control.forceprofile import ForceProfile
from ..protocol.profiles import FirmwareProfile
from ..safety.machine import Verdict
from ..safety.states import State

SURFACE_M = 0.008
AFTER_S = 1.0  # run past the profile's end
SETTLE_S = 0.5  # the contact transient, before the figures count (profiles start holding)
CONTACT_WAIT_S = 5.0


@dataclass(frozen=True, slots=True)
class ProfileResult:
    name: str
    scenario: str
    duration_s: float
    rmse_n: float  # true force against the profile's setpoint, over the profile
    max_abs_err_n: float
    mean_err_n: float
    max_n: float
    min_n: float
    exit: str

    def as_json(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) else v)
                for k, v in ((f, getattr(self, f)) for f in self.__slots__)}


def run_profile(cfg: AppConfig, firmware: FirmwareProfile, profile: ForceProfile, *,
                breathing: bool | None = None, seed: int = 1) -> ProfileResult:
    """Track ``profile``; raises ValueError naming the reasons if it is refused."""
    problems = profile_problems(profile, cfg)
    if problems:
        raise ValueError("; ".join(problems))
    breathes = breathing if breathing is not None else any(
        isinstance(s, BreathingSegment) for s in profile.segments)
    cfg = replace(cfg, control=replace(cfg.control, force_n=profile.start_n, auto_arm=True),
                  sim=replace(cfg.sim, enabled=True, motion_start_s=0.0,
                              params=replace(cfg.sim.params, surface_m=SURFACE_M)))
    sim = configured_rig(cfg, firmware, motion="breathing" if breathes else "none", seed=seed,
                         prefix="profile")
    try:
        app = sim.appliance(cfg)
        verdicts: list[Verdict] = []
        app.submit_profile(profile, verdicts.append)
        errs: list[float] = []
        forces: list[float] = []
        stop = threading.Event()
        start = [math.nan]

        def on_tick(now: float) -> None:
            if app.state is State.IN_CONTACT and math.isnan(start[0]):
                start[0] = now
            if math.isnan(start[0]):
                if now > CONTACT_WAIT_S:
                    stop.set()
                return
            f = sim.plant.state.contact_n
            if SETTLE_S <= now - start[0] <= profile.duration_s:
                errs.append(f - app.setpoint_n)
                forces.append(f)
            if now - start[0] > profile.duration_s + AFTER_S or app.state is State.FAULT:
                stop.set()

        app.run(stop, on_tick=on_tick)
        exit_reason = "done"
        if verdicts and not verdicts[0].accepted:
            raise ValueError(verdicts[0].reason)
        if app.state is State.FAULT:
            exit_reason = f"FAULT: {app.machine.fault_cause}"
        elif math.isnan(start[0]):
            exit_reason = "no contact"
        n = len(errs) or 1
        return ProfileResult(
            profile.name or "profile", "breathing" if breathes else "static",
            profile.duration_s, math.sqrt(sum(e * e for e in errs) / n),
            max((abs(e) for e in errs), default=math.nan), sum(errs) / n,
            max(forces, default=math.nan), min(forces, default=math.nan), exit_reason)
    finally:
        sim.close()


__all__ = ["ProfileResult", "run_profile"]
