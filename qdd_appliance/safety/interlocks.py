"""The interlocks: every check the loop runs each tick, each with its policy.

| interlock | watches | policy |
|---|---|---|
| force limit | estimate; FT300 (two samples in a row); the stopping bound (below) | trip, zero |
| force rate | estimated force rising faster than the limit | debounce, trip, zero |
| travel | probe outside the soft limits while energised | trip, zero |
| end zone | outward speed near the outer soft limit | derate: no outward push |
| encoder | position jumps no probe can make | drop the frame; N in a row: trip |
| velocity | probe speed | debounce, trip, zero |
| temperature | motor driver temperature | derate linearly, then trip, zero |
| motor error | any non-zero error code | trip, zero |
| status timeout | no status for N control periods | trip, zero |
| frozen status | identical status values while energised | trip, zero |
| bus | consecutive failed sends | trip, zero (the firmware timeout is the backstop) |
| estimator | non-finite or exploding covariance | trip, zero |
| FT300 disagreement | the current model's residual against the FT300 | debounce, release |
| FT300 implausible | the sensorless estimate well above the FT300 | debounce, zero |
| FT300 dropout | no sample in fused mode | trip, release |
| deadlines | a burst of missed deadlines | trip, zero |
| status plausible | a temperature below -20 C; a current far from the command | trip, zero |

The stopping bound is what makes the limit hold although the FT300 is 10-20 ms late
and the estimate lags a fast rise: from the last FT300 sample (force F_s with the
probe at x_s), the force now is at most F_s + k_max (x - x_s), and stopping a probe
moving outward at v (effective mass m) adds at most v sqrt(k_max m) before it comes to
rest, with k_max the stiffest tissue assumed (``safety.tissue_stiffness_max_n_per_m``).
Within ``safety.force_guard_band_n`` of the limit the bound first governs: no more
push than holds the present force, so friction and the tissue brake the probe; past
the limit, the loop trips before the force gets there.

The FT300 plausibility check runs a second, sensorless estimator (current and
encoder only) beside the fused one: when it says the tissue carries more than
``safety.ft_disagree_n`` (plus a quarter of the FT300's reading) above what the FT300
reads, for ``CONSISTENCY_DEBOUNCE_S``,
the sensor is lying (a dead sensor streaming zeros, a broken cable) and the force
controller is pushing blind: trip, zero current. Only that direction is checked: an
FT300 reading too high makes the controller back off, which is safe.

Each check is a method taking plain values and the time (checks.py);
:meth:`Interlocks.assess` runs them in order on the tick's
:class:`~.record.TickRecord` and returns an :class:`~.record.Assessment`: the first
trip, and the limits :meth:`Interlocks.limit_current` then applies (record.py). Nothing
here allocates on a good tick.
"""

from __future__ import annotations

import math
from collections import deque

from .checks import (
    CONSISTENCY_SETTLE_S,
    STATUS_SURPLUS_LIMIT,
    Checks,
    Held,
)
from .faults import Fault, Limit, Trip
from .limits import SafetyConfig
from .record import CLEAR, Assessment, TickRecord
from .states import ENERGISED, State
from .thermal import I2t


class Interlocks(Checks):
    def __init__(self, cfg: SafetyConfig, *, rate_hz: float, fused: bool,
                 moving_mass_kg: float = 0.7, force_per_amp: float = 9.7,
                 damping_n_s_per_m: float = 0.0,
                 error_name: dict[int, str] | None = None,
                 rated_current_a: float = math.inf, peak_current_a: float = math.inf) -> None:
        """``rated_current_a`` and ``peak_current_a``: the motor's, for the i2t model
        (safety/thermal.py; infinite: none)."""
        self.force_per_amp = force_per_amp
        self.damping_n_s_per_m = damping_n_s_per_m
        self.push_cap_a = math.inf  # the stopping bound's governor (see the module)
        self.active_limit = Limit.NONE  # which limit shaped the last command (limit_current)
        self.moving_mass_kg = moving_mass_kg
        self.rate_hz = rate_hz  # the configured (highest) rate: the periods' unit
        self.run_rate_hz = rate_hz  # the rate the loop runs at (set_rate)
        self.fused = fused
        self.i2t = I2t(rated_current_a, peak_current_a, cfg.i2t_peak_s)
        self.configure(cfg)
        self._error_name = error_name or {}
        self.derate = 1.0  # current-limit factor (temperature)
        self.warnings = Fault.NONE  # conditions that derate or warn without a trip
        self.reset()

    def configure(self, cfg: SafetyConfig) -> None:
        """New thresholds (a parameter set): the debounces (and the winding's heat)
        carry on."""
        self.cfg = cfg
        self.i2t.set_peak_s(cfg.i2t_peak_s)
        self.stop_impedance = math.sqrt(cfg.tissue_stiffness_max_n_per_m * self.moving_mass_kg)
        self.status_timeout_s = cfg.status_timeout_s(self.rate_hz)
        self.deadline_burst = max(1, int(cfg.deadline_burst * self.run_rate_hz / self.rate_hz))

    def set_rate(self, rate_hz: float) -> None:
        """The loop runs at ``rate_hz`` (at most the configured rate). Safety does not
        relax at a slower rate: the status timeout stays the same in seconds (its periods
        are the configured rate's), and the deadline burst the same in lost time (fewer
        missed periods of the slower loop, at least one)."""
        self.run_rate_hz = rate_hz
        self.configure(self.cfg)

    def reset(self, now: float = 0.0, missed: int = 0) -> None:
        """Forget every debounce (at start and after a fault reset). ``missed`` is the
        scheduler's count of missed deadlines so far: it is cumulative, and only misses
        after the reset may count toward a new burst."""
        self._rate_high = Held()
        self._too_fast = Held()
        self._disagreeing = Held()
        self._lying = Held()  # the FT300 well below the sensorless twin
        self._current_off = Held()  # the reported current far from the command
        self._speed_off = Held()  # the reported speed far from the encoder's progress
        self._in_contact = Held()
        self._off_track = Held()  # the force far from its setpoint
        self._glitches = 0
        self._last_x: float | None = None
        self._frozen_key: tuple[float, float, float, float] | None = None
        self._frozen_since = now
        self._misses: deque[tuple[float, int]] = deque()
        self._model_lp = math.nan  # low-passed sensorless force estimate
        self._ft_lp = math.nan
        self._lp_t = math.nan
        self._missed_base = missed
        self.bus_errors = 0
        self.derate = 1.0
        self.warnings = Fault.NONE
        self.i2t_cap_a = math.inf  # the winding's current limit (i2t; the heat itself stays)

    # --- per-frame ----------------------------------------------------------------

    def encoder_plausible(self, x_m: float) -> bool:
        """False for a position no probe could reach from the last one (a glitch): the
        loop drops that frame. Consecutive glitches are counted for :meth:`assess`."""
        last = self._last_x
        if not math.isfinite(x_m) or (last is not None
                                      and abs(x_m - last) > self.cfg.encoder_jump_m):
            self._glitches += 1
            if self._glitches >= self.cfg.encoder_glitch_limit:
                self._last_x = x_m if math.isfinite(x_m) else last  # accept the new place
            return False
        self._glitches = 0
        self._last_x = x_m
        return True

    def bus_result(self, ok: bool) -> None:
        self.bus_errors = 0 if ok else self.bus_errors + 1

    # --- per-tick -----------------------------------------------------------------

    def assess(self, rec: TickRecord) -> Assessment:
        """The first interlock that trips this tick (or none), and the limits the current
        keeps (:meth:`limit_current` takes them). Updates the derate and the governor."""
        trip = self._first_trip(rec)
        derate, i2t_cap, push_cap = self.derate, self.i2t_cap_a, self.push_cap_a
        if (trip is None and derate == 1.0 and i2t_cap == math.inf
                and push_cap == math.inf):
            return CLEAR
        return Assessment(trip, derate, i2t_cap, push_cap)

    def _first_trip(self, rec: TickRecord) -> Trip | None:
        state, now = rec.state, rec.t
        energised = state in ENERGISED
        self._in_contact(state is State.IN_CONTACT, now, 0.0)  # since when in contact
        trip = self._device(rec, energised)
        if trip is not None:
            return trip
        c, est = self.cfg, rec.estimate
        if self._glitches >= c.encoder_glitch_limit:
            return Trip(Fault.TRAVEL, f"encoder implausible: {self._glitches} position jumps "
                        f"over {c.encoder_jump_m * 1000:g} mm in a row", self._glitches)
        if not rec.estimator_ok:
            return Trip(Fault.ESTIMATOR, "force estimator diverged")
        force_n = est.force_n
        trip = self._force(now, energised, force_n, rec.force_rate_n_s, rec.ft_pair_min_n,
                           rec.ft_age_s)
        self.push_cap_a = math.inf
        if trip is None and energised:
            trip = self._stopping(max(force_n, rec.ft_ref_n + c.tissue_stiffness_max_n_per_m
                                      * max(0.0, est.position_m - rec.ft_ref_x_m)
                                      if rec.ft_age_s <= c.ft_dropout_s else force_n),
                                  est.velocity_m_s)
        if trip is not None:
            return trip
        if energised:
            trip = self._energised(rec)
            if trip is not None:
                return trip
        else:
            self._lp_t = math.nan  # the filters restart with the next energised tick
        return self._deadlines(now, rec.missed)

    def _device(self, rec: TickRecord, energised: bool) -> Trip | None:
        """The bus, the status's timeliness, and what the motor reports."""
        c, now = self.cfg, rec.t
        if self.bus_errors >= c.bus_error_limit:
            return Trip(Fault.BUS_ERROR, f"{self.bus_errors} commands in a row failed to send",
                        self.bus_errors)
        age = rec.status_age_s
        if age > self.status_timeout_s:
            return Trip(Fault.STATUS_TIMEOUT, f"no motor status for {age * 1000:.0f} ms "
                        f"(limit {c.status_timeout_periods} periods, "
                        f"{self.status_timeout_s * 1000:.0f} ms)", age)
        surplus = rec.status_surplus
        if surplus > STATUS_SURPLUS_LIMIT:
            return Trip(Fault.MOTOR_ERROR, f"{surplus} more statuses than commands: "
                        f"another node answers on the motor's id", surplus)
        status = rec.status
        if status is None:
            return None
        if status.error_code:
            code = status.error_code
            name = self._error_name.get(code, f"error {code}")
            return Trip(Fault.MOTOR_ERROR, f"motor reports error {code}: {name}", code)
        trip = self._temperature(status.temperature_c)
        if trip is None:
            trip = self._winding(now, status.current_a)
        if trip is None:
            trip = self._current(now, status.current_a, rec.commanded_a)
        if trip is None and rec.new_status:
            trip = self._frozen(now, status, energised)
        if trip is None and rec.new_status and energised:
            trip = self._speed(now, rec.motor_velocity_m_s, rec.encoder_speed_m_s)
        return trip

    def _energised(self, rec: TickRecord) -> Trip | None:
        """While energised: travel and speed, force tracking in contact, and, fused, the
        FT300's dropout, disagreement and plausibility."""
        now, est, state = rec.t, rec.estimate, rec.state
        trip = self._motion(now, est.position_m, est.velocity_m_s)
        if trip is None and state is State.IN_CONTACT:
            trip = self._tracking(now, est.force_n, rec.setpoint_n)
        if trip is not None or not self.fused:
            return trip
        trip = self._ft(now, est.friction_residual_n, rec.ft_age_s)
        settled = self._in_contact(state is State.IN_CONTACT, now, CONSISTENCY_SETTLE_S)
        if trip is None:
            trip = self._ft_plausible(now, rec.model_force_n, rec.ft_latest_n, rec.ft_age_s,
                                      settled)
        return trip

    # --- output -------------------------------------------------------------------

    def limit_current(self, amps: float, limits: Assessment, rec: TickRecord, *,
                      max_a: float, peak_a: float = 0.0) -> float:
        """The current after the derating interlocks, with this tick's ``limits`` (what
        :meth:`assess` returned for ``rec``): the limit with its damping headroom,
        the temperature derate, the stopping bound's governor, and, near the outer soft
        limit, no outward push while moving outward faster than the end-zone speed.

        Damping headroom: ``max_a`` is what may push the probe at standstill. Current
        beyond it, up to ``peak_a``, is allowed only in the direction the probe already
        moves, and only as much as the motor's damping takes at that speed, c v / Kf,
        with v the smallest of three speeds that must all agree on the direction: the
        estimator's, the status frame's, and the encoder's progress over the last 10 ms
        (a frozen status repeats a speed while its position stands still: no headroom).
        So the force to spare beyond damping is never more than
        ``max_a`` gives at standstill, while the probe can still follow a surface that
        moves fast (at 125 mm/s the damping alone takes 58 N, all that 6 A gives)."""
        est = rec.estimate
        velocity_m_s = est.velocity_m_s
        cap = max_a
        if peak_a > max_a and amps != 0.0:
            sign = math.copysign(1.0, amps)
            same = min(velocity_m_s * sign, rec.motor_velocity_m_s * sign,
                       rec.encoder_speed_m_s * sign)
            if same > 0.0:
                cap = min(peak_a, max_a + self.damping_n_s_per_m * same / self.force_per_amp)
        active = Limit.NONE
        derated = cap * limits.derate
        cap = min(derated, limits.i2t_cap_a)
        push_cap = limits.push_cap_a
        if amps > push_cap and velocity_m_s > 0.0:
            amps, active = push_cap, Limit.PUSH_CAP
        if amps > cap or amps < -cap:
            amps = math.copysign(cap, amps)
            active = (Limit.I2T if cap < derated else
                      Limit.TEMP_DERATE if limits.derate < 1.0 else Limit.CURRENT)
        c = self.cfg
        if (amps > 0.0 and est.position_m > c.travel_max_m - c.end_zone_m
                and velocity_m_s > c.end_zone_speed_m_s):
            amps, active = 0.0, Limit.END_ZONE
        self.active_limit = active
        return amps


__all__ = ["Interlocks"]
