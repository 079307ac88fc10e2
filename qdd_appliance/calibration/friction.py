"""The friction sweep: sliding friction and damping at the probe, from current and encoder.

With the probe free (nothing against it), constant currents drive it out and back
along the rail, level by level. Once a segment's speed is steady, the force the
motor puts on the belt balances friction, damping and any constant bias (gravity
along a tilted rail):

    force_per_amp * I = F_c sign(v) + c v + F_0

and least squares over the segments gives F_c, c and F_0. F_c less the rail's
nominal share is the gearbox's sliding friction, ``[model] gear_coulomb_n``:
the number the sensorless estimator believes. Only the motor is needed.

The same procedure runs on the device (real time, the configured bus) and on the
virtual plant (lockstep in ``qdd plant characterize``, real time in ``qdd
calibrate friction`` with a sim config): the motor and the clock are passed in.

It is guarded like the appliance, because the motor is strong enough to hurt:

* every exit, normal or not, ends with zero current;
* it first only listens, and refuses if another sender commands the motor (a
  running appliance);
* a segment ends early when the probe comes within ``guard_m`` of a soft travel
  limit in the direction it moves, so it never drives into an end stop;
* a status older than ``status_timeout_s``, a motor error code, or a speed
  above ``speed_limit_m_s`` stops the sweep at zero current and raises;
* :func:`check_plan` refuses levels whose stall force (force per amp times
  current, what a blocked probe would press with) reaches the force limit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..clock import Clock
from ..errors import CalibrationError, ConfigError
from ..hardware.driver import AkMotor, first_status, refuse_other_commander
from .linefit import line


@dataclass(frozen=True, slots=True)
class SweepPlan:
    """What the sweep drives and where it stops."""

    levels_a: tuple[float, ...] = (0.5, 0.7, 0.9, 1.1)
    segment_s: float = 0.8  # each direction at each level
    rate_hz: float = 1000.0
    settle_share: float = 0.3  # of a segment, before its speed counts as steady
    end_share: float = 0.95  # of a segment, the last sample that counts
    guard_m: float = 0.004  # end a segment this close to a soft limit it moves towards
    speed_limit_m_s: float = 0.2
    status_timeout_s: float = 0.05
    travel_min_m: float = 0.0
    travel_max_m: float = 0.049
    listen_s: float = 0.1  # first, only listen: another commander refuses the sweep
    min_sliding_speed_m_s: float = 1e-3  # slower: stuck, or stick-slip (not steady sliding)
    steady_tolerance: float = 0.15  # the two halves' speeds may differ by this share

    def scaled(self, factor: float) -> SweepPlan:
        """The levels times ``factor``: the same forces on a motor with other force per amp."""
        return replace(self, levels_a=tuple(a * factor for a in self.levels_a))


@dataclass(slots=True)
class Segment:
    """One constant-current segment: its current and its (time, belt position) samples,
    the time counted from the segment's start."""

    amps: float
    samples: list[tuple[float, float]] = field(default_factory=list)
    cut_short: bool = False  # ended at a travel guard


@dataclass(frozen=True, slots=True)
class FrictionFit:
    coulomb_n: float
    damping_n_s_per_m: float
    bias_n: float  # the motor's push against a constant inward force (gravity on a tilt)
    segments_used: int
    segments_run: int
    residual_rms_n: float
    speeds_m_s: tuple[float, ...]


def check_plan(plan: SweepPlan, *, force_per_amp_n: float, force_limit_n: float) -> None:
    """Refuse a plan that could press harder than the force limit, or cannot run."""
    if not plan.levels_a or any(not (math.isfinite(a) and a > 0) for a in plan.levels_a):
        raise ConfigError(f"friction sweep: levels must be positive currents, "
                          f"got {plan.levels_a}")
    stall = force_per_amp_n * max(plan.levels_a)
    if stall >= force_limit_n:
        raise ConfigError(f"friction sweep: {max(plan.levels_a):g} A would press a blocked "
                          f"probe with {stall:.1f} N, at or above the force limit "
                          f"{force_limit_n:g} N; use smaller levels")
    if plan.travel_max_m - plan.travel_min_m <= 2 * plan.guard_m:
        raise ConfigError(f"friction sweep: the travel {plan.travel_min_m * 1000:g}.."
                          f"{plan.travel_max_m * 1000:g} mm leaves no room inside the "
                          f"{plan.guard_m * 1000:g} mm guards")
    if not 0.0 <= plan.settle_share < plan.end_share <= 1.0:
        raise ConfigError("friction sweep: need 0 <= settle_share < end_share <= 1, got "
                          f"{plan.settle_share:g}, {plan.end_share:g}")


def run_sweep(motor: AkMotor, clock: Clock, plan: SweepPlan, *, radius_m: float,
              stop: Callable[[], bool] = lambda: False,
              progress: Callable[[str], None] = lambda _: None) -> list[Segment]:
    """Drive the segments and record the encoder; zero current on every way out.

    At each level the first segment goes towards the end with more room (on a
    device the probe may rest anywhere), the second comes back as long. ``stop``
    is asked every tick (a signal handler's flag): true ends the sweep at zero
    current with :class:`CalibrationError`. ``progress`` hears of each segment as it
    starts (``segment 3/16: +0.40 A``)."""
    dt = 1.0 / plan.rate_hz
    ticks = max(1, round(plan.segment_s * plan.rate_hz))
    mid = 0.5 * (plan.travel_min_m + plan.travel_max_m)
    segments: list[Segment] = []
    try:
        refuse_other_commander(motor, clock, listen_s=plan.listen_s, period_s=dt)
        x = first_status(motor, clock, period_s=dt,
                         timeout_s=10 * plan.status_timeout_s).position_rad * radius_m
        total = 2 * len(plan.levels_a)
        for amps in plan.levels_a:
            first = 1.0 if x <= mid else -1.0
            for sign in (first, -first):
                seg = Segment(sign * amps)
                segments.append(seg)
                progress(f"segment {len(segments)}/{total}: {seg.amps:+.2f} A")
                x = _drive(motor, clock, plan, seg, ticks, dt, radius_m, x, stop)
    finally:
        motor.safe_zero()
    return segments


def _drive(motor: AkMotor, clock: Clock, plan: SweepPlan, seg: Segment, ticks: int,
           dt: float, radius_m: float, x: float, stop: Callable[[], bool]) -> float:
    t0 = clock.now()
    direction = math.copysign(1.0, seg.amps)
    for k in range(ticks):
        if stop():  # run_sweep's finally sends the zero
            raise CalibrationError("friction sweep stopped by a signal; zero current sent")
        st = motor.poll()
        motor.check(plan.status_timeout_s)  # a stale status or a motor error: raise
        now = clock.now()
        if st is not None:
            x = st.position_rad * radius_m
            speed = st.velocity_rad_s * radius_m
            if abs(speed) > plan.speed_limit_m_s:
                raise CalibrationError(
                    f"friction sweep stopped: the probe moved at {speed * 1000:+.0f} mm/s "
                    f"at {seg.amps:+.2f} A, above the sweep's "
                    f"{plan.speed_limit_m_s * 1000:g} mm/s (is the probe free, and the "
                    "profile's torque constant right?)")
            seg.samples.append((now - t0, x))
        if (direction > 0 and x > plan.travel_max_m - plan.guard_m) or (
                direction < 0 and x < plan.travel_min_m + plan.guard_m):
            seg.cut_short = True
            motor.zero()
            return x
        motor.command_current(seg.amps)
        clock.sleep_until(t0 + (k + 1) * dt)
    motor.zero()
    return x


def fit_friction(segments: list[Segment], plan: SweepPlan, *,
                 force_per_amp_n: float) -> FrictionFit:
    """F_c, c and F_0 by least squares over the segments whose speed was steady."""
    rows: list[tuple[float, float, float]] = []
    forces: list[float] = []
    speeds: list[float] = []
    for seg in segments:
        steady = [(t, x) for t, x in seg.samples
                  if plan.settle_share * plan.segment_s <= t < plan.end_share * plan.segment_s]
        if len(steady) < 20:
            continue  # cut short before it was steady
        half = len(steady) // 2
        fits = [line([t for t, _ in part], [x for _, x in part])
                for part in (steady, steady[:half], steady[half:])]
        if any(f is None for f in fits):
            continue  # samples without a time base to fit a speed to
        v, v1, v2 = (f[0] for f in fits if f is not None)
        if abs(v) < plan.min_sliding_speed_m_s or math.copysign(1.0, v) != math.copysign(
                1.0, seg.amps):
            continue  # did not break away (or was pushed): no sliding friction to read
        if abs(v1 - v2) > plan.steady_tolerance * abs(v) + plan.min_sliding_speed_m_s / 2:
            continue  # slowing or speeding up: something touched it, or it stuck
        rows.append((math.copysign(1.0, v), v, 1.0))
        forces.append(force_per_amp_n * seg.amps)
        speeds.append(v)
    directions = {r[0] for r in rows}
    if len(rows) < 4 or len(directions) < 2:
        raise CalibrationError(
            f"friction sweep: the probe slid steadily in {len(rows)} of {len(segments)} "
            f"segments, in {len(directions)} direction(s); it needs 4, both ways (is the "
            "probe free? larger levels?)")
    a, b = np.array(rows), np.array(forces)
    if np.linalg.matrix_rank(a) < 3:
        raise CalibrationError("friction sweep: every steady segment ran at the same speed "
                               "both ways, which cannot tell friction from damping (use "
                               "more than one level)")
    (coulomb, damping, bias), *_ = np.linalg.lstsq(a, b, rcond=None)
    residual = b - a @ np.array([coulomb, damping, bias])
    return FrictionFit(coulomb_n=float(coulomb), damping_n_s_per_m=float(damping),
                       bias_n=float(bias), segments_used=len(rows),
                       segments_run=len(segments),
                       residual_rms_n=float(np.sqrt(np.mean(residual ** 2))),
                       speeds_m_s=tuple(speeds))


__all__ = ["FrictionFit", "Segment", "SweepPlan", "check_plan", "fit_friction", "run_sweep"]
