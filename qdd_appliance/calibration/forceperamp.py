"""The static force per amp: the probe on a rigid stop, the FT300 reading what it presses.

A small preload seats the probe on the stop; then the current steps up, level by
level, and the FT300's mean force over the steady part of each step is recorded.
On a monotone sweep the gearbox always sticks the same way, so friction is a
constant offset and leaves the slope: force per amp = N K_t / r, and from it
this device's K_t, ``[model] torque_constant_nm_per_a`` (the profile's is the
model's; a motor 10 % stronger than believed trips the default controller,
docs/benchmarks.md).

The same procedure runs in lockstep on the bench plant (``qdd plant
characterize``) and in real time on the configured motor and FT300 (``qdd
calibrate force-per-amp``): the motor, the force source and the clock are passed
in. Its guards:

* every exit, normal or not, ends with zero current;
* it first only listens, and refuses if another sender commands the motor;
* a step whose stall force (nominal force per amp times current) reaches the
  force limit is refused before anything moves (:func:`check_plan`);
* an FT300 sample at or above the force limit stops it;
* the probe moving more than ``max_travel_m`` from where the preload seated it,
  beyond the belt's nominal stretch, stops it (it is not on a stop, or the stop
  gave way);
* no FT300 sample for ``ft_timeout_s``, a status older than ``status_timeout_s``,
  a motor error code, or ``stop()`` stops it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ..clock import Clock
from ..errors import CalibrationError, ConfigError
from ..hardware.driver import AkMotor, first_status, refuse_other_commander
from ..hardware.forcesample import ForceSample
from .linefit import line

if TYPE_CHECKING:  # the appliance is not needed at run time: a poll() is all it asks
    from ..appliance.core import ForceSource


@dataclass(frozen=True, slots=True)
class StepPlan:
    preload_a: float = 0.5
    preload_s: float = 2.0
    levels_a: tuple[float, ...] = (0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2)
    hold_s: float = 3.0  # long holds: the FT300 is noisy (0.56 N on the arm)
    settle_share: float = 1 / 3  # of a hold, before its force counts
    rate_hz: float = 1000.0
    max_travel_m: float = 0.003
    ft_timeout_s: float = 0.2
    status_timeout_s: float = 0.05
    listen_s: float = 0.1  # first, only listen: another commander refuses the steps

    def scaled(self, factor: float) -> StepPlan:
        """The currents times ``factor``: the same forces on a motor with other force per amp."""
        return replace(self, preload_a=self.preload_a * factor,
                       levels_a=tuple(a * factor for a in self.levels_a))


@dataclass(slots=True)
class Step:
    """One level: its current, the window of its steady part (on the clock the FT300
    stamps with: plant time in lockstep, the host's monotonic time in real time),
    and the FT300 samples measured inside it."""

    amps: float
    t_start: float = 0.0
    t_end: float = 0.0
    forces: list[float] = field(default_factory=list)


@dataclass(frozen=True, slots=True)
class ForcePerAmpFit:
    force_per_amp_n_per_a: float
    offset_n: float  # force at zero current on the line: minus the friction's share
    residual_rms_n: float  # of the step means about the line
    steps: tuple[tuple[float, float, int], ...]  # (amps, mean force, samples)


def check_plan(plan: StepPlan, *, force_per_amp_n: float, force_limit_n: float) -> None:
    """Refuse a plan that could press harder than the force limit, or cannot fit."""
    levels = (plan.preload_a, *plan.levels_a)
    if len(plan.levels_a) < 3 or any(not (math.isfinite(a) and a > 0) for a in levels):
        raise ConfigError(f"force per amp: need 3 or more positive levels, got {levels}")
    if list(plan.levels_a) != sorted(set(plan.levels_a)):
        raise ConfigError("force per amp: levels must rise (a monotone sweep keeps the "
                          f"friction's sign), got {plan.levels_a}")
    stall = force_per_amp_n * max(levels)
    if stall >= force_limit_n:
        raise ConfigError(f"force per amp: {max(levels):g} A would press with about "
                          f"{stall:.1f} N, at or above the force limit {force_limit_n:g} N; "
                          "use smaller levels")


def run_steps(motor: AkMotor, sensor: ForceSource, clock: Clock, plan: StepPlan, *,
              radius_m: float, force_limit_n: float, force_per_amp_n: float,
              belt_stiffness_n_per_m: float,
              stop: Callable[[], bool] = lambda: False) -> list[Step]:
    """Preload, then step the current up; each step gets the FT300 samples measured in
    its steady part (by the sensor's own stamp, so its latency moves nothing).

    The encoder is on the motor side of the belt, so on a rigid stop it still moves
    by the belt's stretch, nominally force per amp times the current above the
    preload over the belt stiffness; the travel guard allows that and
    ``max_travel_m`` more."""
    dt = 1.0 / plan.rate_hz
    steps = [Step(a) for a in plan.levels_a]
    schedule: list[tuple[float, float, Step | None]] = [
        (plan.preload_a, plan.preload_s, None), *((s.amps, plan.hold_s, s) for s in steps)]
    samples: list[tuple[float, float]] = []
    seated: float | None = None
    try:
        refuse_other_commander(motor, clock, listen_s=plan.listen_s, period_s=dt)
        first_status(motor, clock, period_s=dt, timeout_s=10 * plan.status_timeout_s)
        last_force_t = clock.now()
        for amps, hold, step in schedule:
            t0 = clock.now()
            if step is not None:
                step.t_start, step.t_end = t0 + plan.settle_share * hold, t0 + hold
            for k in range(max(1, round(hold * plan.rate_hz))):
                if stop():
                    raise CalibrationError("force per amp stopped by a signal; zero "
                                           "current sent")
                st = motor.poll()
                motor.check(plan.status_timeout_s)
                now = clock.now()
                if st is not None and seated is not None:
                    stretch = force_per_amp_n * (amps - plan.preload_a) / belt_stiffness_n_per_m
                    _check_on_stop(st.position_rad * radius_m - seated, stretch, amps, plan)
                if _take_forces(sensor.poll(), amps, force_limit_n, samples):
                    last_force_t = now
                if now - last_force_t > plan.ft_timeout_s:
                    raise CalibrationError(f"force per amp stopped: no FT300 sample for "
                                           f"{now - last_force_t:.2f} s")
                motor.command_current(amps)
                clock.sleep_until(t0 + (k + 1) * dt)
            if seated is None and motor.last_status is not None:  # the preload is done
                seated = motor.last_status.position_rad * radius_m
    finally:
        motor.safe_zero()
    for step in steps:
        step.forces = [f for t, f in samples if step.t_start <= t < step.t_end]
    return steps


def _check_on_stop(moved: float, stretch: float, amps: float, plan: StepPlan) -> None:
    """The encoder moved by the belt's stretch and at most ``max_travel_m`` more."""
    if abs(moved - stretch) > plan.max_travel_m:
        raise CalibrationError(
            f"force per amp stopped: the belt moved {moved * 1000:+.1f} mm at "
            f"{amps:g} A, {stretch * 1000:.1f} mm of it the belt's stretch "
            f"(more than {plan.max_travel_m * 1000:g} mm beyond): the probe "
            "is not on a rigid stop")


def _take_forces(polled: list[ForceSample], amps: float, force_limit_n: float,
                 samples: list[tuple[float, float]]) -> bool:
    """Keep the finite samples (CalibrationError at the force limit); whether any came."""
    for s in polled:
        if not math.isfinite(s.force_n):
            continue
        if s.force_n >= force_limit_n:
            raise CalibrationError(
                f"force per amp stopped: the FT300 read {s.force_n:.1f} N at "
                f"{amps:g} A, at or above the force limit {force_limit_n:g} N")
        samples.append((s.t_measured, s.force_n))
    return bool(polled)


def fit_force_per_amp(steps: list[Step]) -> ForcePerAmpFit:
    """The slope of the step means against current, by least squares."""
    rows = [(s.amps, float(np.mean(s.forces)), len(s.forces)) for s in steps
            if s.forces and all(math.isfinite(f) for f in s.forces)]
    if len({a for a, _, _ in rows}) < 3:
        raise CalibrationError(f"force per amp: {len(rows)} steps with FT300 samples at "
                               f"{len({a for a, _, _ in rows})} currents, need 3 currents")
    arr = np.array([(a, f) for a, f, _ in rows])
    fit = line(arr[:, 0].tolist(), arr[:, 1].tolist())
    if fit is None:  # three distinct finite currents nearly equal
        raise CalibrationError("force per amp: the steps cannot be fitted")
    slope, intercept = fit
    residual = arr[:, 1] - (slope * arr[:, 0] + intercept)
    if slope <= 0:
        raise CalibrationError(f"force per amp: the force did not rise with the current "
                               f"(slope {slope:.2f} N/A); is the FT300's axis_sign right?")
    return ForcePerAmpFit(force_per_amp_n_per_a=slope, offset_n=intercept,
                          residual_rms_n=float(np.sqrt(np.mean(residual ** 2))),
                          steps=tuple(rows))


__all__ = ["ForcePerAmpFit", "Step", "StepPlan", "check_plan",
           "fit_force_per_amp", "run_steps"]
