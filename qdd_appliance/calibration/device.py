"""Calibrations that run through the motor in real time: on the device, or in-process on
the virtual plant with a sim config (``qdd calibrate ...``). The clock is injected: a
:class:`~..clock.LockstepClock` steps the sim config's in-process plant in simulated time
(``qdd calibrate ... --lockstep``; on the device path, whatever the caller hooked to it).

The appliance must not be running (``systemctl stop qdd-appliance``): these command the
motor itself, and two commanders on one motor is a fault.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

from ..app.configured import configured_motor
from ..clock import Clock, LockstepClock, MonotonicClock
from ..config.app import AppConfig
from ..protocol.profiles import FirmwareProfile
from .characterize import (
    RIGID_STOP,
    force_per_amp_nominal,
    force_per_amp_report,
    friction_report,
    step_plan,
    sweep_plan,
)
from .forceperamp import check_plan as check_steps
from .forceperamp import fit_force_per_amp, run_steps
from .friction import check_plan, fit_friction, run_sweep

#: Real time is less regular than lockstep: a status may come late by a scheduler hiccup.
#: At the sweep's speeds (~20 mm/s at 1.1 A on the AK60-6) 0.1 s is 2 mm, inside the guard.
STATUS_TIMEOUT_S = 0.1
#: On a rigid stop at a constant current a late status changes nothing the motor does,
#: so the steps allow a longer hiccup (the firmware's own timeout is 1 s).
BLOCKED_STATUS_TIMEOUT_S = 0.25
FREE_SURFACE_M = 10.0  # sim: the tissue moved out of reach, as "the probe is free" asks


def _stepped(clock: Clock) -> LockstepClock | None:
    """The clock that steps a sim config's plant; None: the plant runs in real time."""
    return clock if isinstance(clock, LockstepClock) else None


def friction_from_config(cfg: AppConfig, profile: FirmwareProfile, *,
                         clock: Clock | None = None,
                         stop: Callable[[], bool] = lambda: False,
                         progress: Callable[[str], None] = lambda _: None) -> dict[str, Any]:
    """Run the friction sweep on the configured motor, and fit it (in real time unless
    ``clock`` is a lockstep one).

    With ``sim.enabled`` a virtual plant runs in this process, with nothing against
    the probe (its tissue out of reach) and no motion, in the configured pose.
    ``stop`` is asked every tick; true ends the sweep at zero current. ``progress``
    hears of each segment as it starts. ``clock``: default the host's monotonic time."""
    clock = clock or MonotonicClock()
    plan = replace(sweep_plan(cfg, profile, rate_hz=cfg.control.rate_hz),
                   status_timeout_s=STATUS_TIMEOUT_S)
    kf = force_per_amp_nominal(cfg, profile)
    check_plan(plan, force_per_amp_n=kf, force_limit_n=cfg.safety.force_limit_n)
    free = replace(cfg.sim.params, surface_m=FREE_SURFACE_M)
    with configured_motor(cfg, profile, clock=clock.now, plant_params=free,
                          still=True, lockstep=_stepped(clock)) as on:
        segments = run_sweep(on.motor, clock, plan, radius_m=cfg.geometry.pulley_radius_m,
                             stop=stop, progress=progress)
    fit = fit_friction(segments, plan, force_per_amp_n=kf)
    out: dict[str, Any] = {"profile": profile.name, "motor_id": cfg.motor.motor_id,
                           "virtual_plant": cfg.sim.enabled}
    out.update({k: round(v, 4) if isinstance(v, float) else v
                for k, v in friction_report(cfg, profile, fit).items()})
    out["friction_speeds_mm_s"] = [round(v * 1000, 2) for v in fit.speeds_m_s]
    out["segments_cut_at_guard"] = sum(s.cut_short for s in segments)
    return out


def force_per_amp_from_config(cfg: AppConfig, profile: FirmwareProfile, *,
                              clock: Clock | None = None,
                              stop: Callable[[], bool] = lambda: False,
                              hold_s: float | None = None) -> dict[str, Any]:
    """Step the current up with the probe on a rigid stop; the FT300 gives the slope.
    ``hold_s``: each step's hold (default the plan's 3 s; longer for a noisy sensor).

    With ``sim.enabled`` a virtual plant runs in this process with a rigid stop
    0.5 mm ahead of its start position, and its FT300 is the sensor. ``clock``: as for
    :func:`friction_from_config`."""
    clock = clock or MonotonicClock()
    plan = replace(step_plan(cfg, profile, rate_hz=cfg.control.rate_hz),
                   status_timeout_s=BLOCKED_STATUS_TIMEOUT_S)
    if hold_s is not None:
        plan = replace(plan, hold_s=hold_s)
    kf = force_per_amp_nominal(cfg, profile)
    check_steps(plan, force_per_amp_n=kf, force_limit_n=cfg.safety.force_limit_n)
    p = cfg.sim.params
    blocked = replace(p, **{**RIGID_STOP, "surface_m": p.start_position_m + 0.0005})
    with configured_motor(cfg, profile, clock=clock.now, plant_params=blocked, still=True,
                          sensor=True, lockstep=_stepped(clock)) as on:
        steps = run_steps(on.motor, on.sensor, clock, plan,
                          radius_m=cfg.geometry.pulley_radius_m,
                          force_limit_n=cfg.safety.force_limit_n, force_per_amp_n=kf,
                          belt_stiffness_n_per_m=cfg.model.belt_stiffness_n_per_m, stop=stop)
    out: dict[str, Any] = {"profile": profile.name, "motor_id": cfg.motor.motor_id,
                           "virtual_plant": cfg.sim.enabled}
    fit = fit_force_per_amp(steps)
    out.update({k: round(v, 5) for k, v in force_per_amp_report(cfg, profile, fit).items()})
    out["steps"] = [{"current_a": a, "force_n": round(f, 3), "samples": n}
                    for a, f, n in fit.steps]
    return out


__all__ = ["BLOCKED_STATUS_TIMEOUT_S", "STATUS_TIMEOUT_S", "force_per_amp_from_config",
           "friction_from_config"]
