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

Each check is a method taking plain values and the time; :meth:`Interlocks.assess`
runs them in order and returns the first trip. Nothing here allocates on a good tick.
"""

from __future__ import annotations

import math
from collections import deque

from ..protocol import MotorStatus
from .faults import Fault, Trip
from .limits import SafetyConfig
from .states import ENERGISED, State
from .thermal import I2t

#: a driver board colder than this is not in a clinic: its temperature reading is broken
TEMP_PLAUSIBLE_MIN_C = -20.0
#: the motor's reported current may stray from the command by this much (the firmware's
#: current loop saturates at speed, against back-EMF)...
CURRENT_BAND_A = 2.0
CURRENT_BAND_FRACTION = 0.5  # ...plus this share of the command...
CURRENT_MISMATCH_S = 0.05  # ...for at most this long
#: statuses beyond one per command (query-reply mode) before the status is not trusted
STATUS_SURPLUS_LIMIT = 3
#: the force-tracking interlock watches from this long after contact
TRACKING_SETTLE_S = 1.0
CONSISTENCY_TAU_S = 0.02  # low-pass of both forces in the FT300 plausibility check
#: ...and the share of the FT300's own reading the twin may exceed it by, on top of
#: ``safety.ft_disagree_n``: the gearbox loses more with the torque it carries (the
#: physical plant's planetary efficiency, which the nominal model does not have yet), so
#: the sensorless twin reads high in proportion to the load (20.2 N against 14.9 N held
#: static at 15 N). A dead sensor reads nothing: its allowance stays ft_disagree_n.
CONSISTENCY_FRACTION = 0.25
CONSISTENCY_DEBOUNCE_S = 0.02
CONSISTENCY_SETTLE_S = 0.3  # judged from this long after contact (not the contact transient)


class _Held:
    """Whether a condition has held without a break for a given time (a debounce)."""

    __slots__ = ("since",)

    def __init__(self) -> None:
        self.since = math.inf

    def __call__(self, holds: bool, now: float, for_s: float) -> bool:
        if not holds:
            self.since = math.inf
            return False
        if self.since == math.inf:
            self.since = now
        return now - self.since >= for_s


class Interlocks:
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
        self._rate_high = _Held()
        self._too_fast = _Held()
        self._disagreeing = _Held()
        self._lying = _Held()  # the FT300 well below the sensorless twin
        self._current_off = _Held()  # the reported current far from the command
        self._in_contact = _Held()
        self._off_track = _Held()  # the force far from its setpoint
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

    def assess(self, now: float, state: State, *, status: MotorStatus | None,
               status_age_s: float, new_status: bool,
               force_n: float, force_rate_n_s: float, residual_n: float,
               ft_pair_min_n: float, ft_age_s: float, ft_ref_n: float, ft_ref_x_m: float,
               position_m: float,
               velocity_m_s: float, estimator_ok: bool, missed: int,
               model_force_n: float = math.nan, ft_latest_n: float = math.nan,
               commanded_a: float = math.nan, status_surplus: int = 0,
               setpoint_n: float = math.nan) -> Trip | None:
        """The first interlock that trips this tick, or None. Updates :attr:`derate`."""
        c = self.cfg
        energised = state in ENERGISED
        self._in_contact(state is State.IN_CONTACT, now, 0.0)  # since when in contact
        if self.bus_errors >= c.bus_error_limit:
            return Trip(Fault.BUS_ERROR, f"{self.bus_errors} commands in a row failed to send",
                        self.bus_errors)
        if status_age_s > self.status_timeout_s:
            return Trip(Fault.STATUS_TIMEOUT, f"no motor status for {status_age_s * 1000:.0f} ms "
                        f"(limit {c.status_timeout_periods} periods, "
                        f"{self.status_timeout_s * 1000:.0f} ms)", status_age_s)
        if status_surplus > STATUS_SURPLUS_LIMIT:
            return Trip(Fault.MOTOR_ERROR, f"{status_surplus} more statuses than commands: "
                        f"another node answers on the motor's id", status_surplus)
        if status is not None:
            if status.error_code:
                code = status.error_code
                name = self._error_name.get(code, f"error {code}")
                return Trip(Fault.MOTOR_ERROR, f"motor reports error {code}: {name}", code)
            trip = self._temperature(status.temperature_c)
            if trip is None:
                trip = self._winding(now, status.current_a)
            if trip is None:
                trip = self._current(now, status.current_a, commanded_a)
            if trip is not None:
                return trip
            if new_status:
                trip = self._frozen(now, status, energised)
                if trip is not None:
                    return trip
        if self._glitches >= c.encoder_glitch_limit:
            return Trip(Fault.TRAVEL, f"encoder implausible: {self._glitches} position jumps "
                        f"over {c.encoder_jump_m * 1000:g} mm in a row", self._glitches)
        if not estimator_ok:
            return Trip(Fault.ESTIMATOR, "force estimator diverged")
        trip = self._force(now, energised, force_n, force_rate_n_s, ft_pair_min_n, ft_age_s)
        self.push_cap_a = math.inf
        if trip is None and energised:
            trip = self._stopping(max(force_n, ft_ref_n + self.cfg.tissue_stiffness_max_n_per_m
                                      * max(0.0, position_m - ft_ref_x_m)
                                      if ft_age_s <= self.cfg.ft_dropout_s else force_n),
                                  velocity_m_s)
        if trip is not None:
            return trip
        if energised:
            trip = self._motion(now, position_m, velocity_m_s)
            if trip is None and state is State.IN_CONTACT:
                trip = self._tracking(now, force_n, setpoint_n)
            if trip is not None:
                return trip
            if self.fused:
                trip = self._ft(now, residual_n, ft_age_s)
                settled = self._in_contact(state is State.IN_CONTACT, now,
                                           CONSISTENCY_SETTLE_S)
                if trip is None:
                    trip = self._ft_plausible(now, model_force_n, ft_latest_n, ft_age_s,
                                              settled)
                if trip is not None:
                    return trip
        else:
            self._lp_t = math.nan  # the filters restart with the next energised tick
        return self._deadlines(now, missed)

    def _ft_plausible(self, now: float, model_n: float, ft_n: float, ft_age_s: float,
                      settled: bool) -> Trip | None:
        """The sensorless estimate (current and encoder only) against the FT300 (module);
        ``settled``: in contact for CONSISTENCY_SETTLE_S."""
        if math.isnan(self._lp_t) or not (math.isfinite(ft_n) and math.isfinite(model_n)):
            self._lp_t, self._model_lp, self._ft_lp = now, model_n, ft_n
            self._lying(False, now, 0.0)
            return None
        dt = now - self._lp_t
        self._lp_t = now
        if dt <= 0.0:
            return None
        a = dt / (CONSISTENCY_TAU_S + dt)
        self._model_lp += a * (model_n - self._model_lp)
        if ft_age_s <= 0.5 * self.cfg.ft_dropout_s:
            self._ft_lp += a * (ft_n - self._ft_lp)
        allowed = self.cfg.ft_disagree_n + CONSISTENCY_FRACTION * max(0.0, self._ft_lp)
        lying = settled and self._model_lp - self._ft_lp > allowed
        if self._lying(lying, now, CONSISTENCY_DEBOUNCE_S):
            return Trip(Fault.FT_DISAGREE, f"current and encoder say {self._model_lp:.1f} N "
                        f"but the FT300 reads {self._ft_lp:.1f} N", self._model_lp)
        return None

    def _tracking(self, now: float, force_n: float, setpoint_n: float) -> Trip | None:
        """In contact (settled), the force too far from its setpoint for too long: the
        controller is not holding what it was asked (a wrong model, a lost surface, a
        probe at its end stop). Released, not cut: the force ramps down."""
        c = self.cfg
        settled = now - self._in_contact.since >= TRACKING_SETTLE_S
        off = (settled and math.isfinite(setpoint_n)  # (no setpoint given: not judged)
               and not abs(force_n - setpoint_n) <= c.force_tracking_n)
        if self._off_track(off, now, c.force_tracking_s):
            return Trip(Fault.FORCE_TRACKING, f"contact force {force_n:.2f} N, setpoint "
                        f"{setpoint_n:.2f} N: more than {c.force_tracking_n:g} N apart for "
                        f"{c.force_tracking_s:g} s", force_n - setpoint_n, "release")
        return None

    def _winding(self, now: float, current_a: float) -> Trip | None:
        """The i2t model (safety/thermal.py): derate, then trip."""
        i2t = self.i2t
        i2t.update(now, current_a)
        cap = i2t.cap_a()
        if cap != self.i2t_cap_a:  # (flag arithmetic is slow: only on change)
            if cap < math.inf:
                self.warnings |= Fault.TEMP_DERATE
            elif self.derate == 1.0:
                self.warnings &= ~Fault.TEMP_DERATE
            self.i2t_cap_a = cap
        if i2t.fraction >= 1.0:
            return Trip(Fault.OVER_TEMP, f"winding i2t at {i2t.energy:.0f} A^2 s, its allowance "
                        f"({i2t.peak_a:g} A for {self.cfg.i2t_peak_s:g} s above "
                        f"{i2t.rated_a:g} A)", i2t.energy)
        return None

    def _current(self, now: float, measured_a: float, commanded_a: float) -> Trip | None:
        """The motor's reported current against the one in force (``commanded_a``, nan:
        unknown). A board that reports 327 A while it is told zero is not to be trusted
        with anything else it reports."""
        if not math.isfinite(commanded_a):
            self._current_off(False, now, 0.0)
            return None
        band = CURRENT_BAND_A + CURRENT_BAND_FRACTION * abs(commanded_a)
        off = not math.isfinite(measured_a) or abs(measured_a - commanded_a) > band
        if self._current_off(off, now, CURRENT_MISMATCH_S):
            return Trip(Fault.MOTOR_ERROR, f"motor reports {measured_a:.2f} A while "
                        f"{commanded_a:.2f} A is commanded (more than {band:.1f} A apart for "
                        f"{CURRENT_MISMATCH_S * 1000:.0f} ms): its status is implausible",
                        measured_a)
        return None

    def _temperature(self, temp_c: float) -> Trip | None:
        c = self.cfg
        if math.isfinite(temp_c) and temp_c < TEMP_PLAUSIBLE_MIN_C:
            self.derate = 0.0
            return Trip(Fault.MOTOR_ERROR, f"motor reports {temp_c:.1f} C, below "
                        f"{TEMP_PLAUSIBLE_MIN_C:g} C: its temperature reading is implausible",
                        temp_c)
        if not math.isfinite(temp_c) or temp_c >= c.temp_trip_c:
            self.derate = 0.0
            return Trip(Fault.OVER_TEMP, f"motor temperature {temp_c:.1f} C at or above "
                        f"{c.temp_trip_c:g} C", temp_c)
        if temp_c > c.temp_derate_c:
            self.derate = (c.temp_trip_c - temp_c) / (c.temp_trip_c - c.temp_derate_c)
            self.warnings |= Fault.TEMP_DERATE
        elif self.derate != 1.0 or self.warnings:  # (flag arithmetic is slow: only on change)
            self.derate = 1.0
            if self.i2t_cap_a == math.inf:  # the winding may be derating too
                self.warnings &= ~Fault.TEMP_DERATE
        return None

    def _frozen(self, now: float, st: MotorStatus, watch: bool) -> Trip | None:
        key = (st.position_rad, st.velocity_rad_s, st.current_a, st.temperature_c)
        if key != self._frozen_key or not watch:
            self._frozen_key, self._frozen_since = key, now
            return None
        if now - self._frozen_since > self.cfg.frozen_status_s:
            return Trip(Fault.STATUS_FROZEN, f"motor status values identical for "
                        f"{(now - self._frozen_since) * 1000:.0f} ms while energised",
                        now - self._frozen_since)
        return None

    def _force(self, now: float, energised: bool, force_n: float, rate_n_s: float,
               ft_pair_min_n: float, ft_age_s: float) -> Trip | None:
        c = self.cfg
        limit = c.force_limit_n
        if force_n > limit:
            return Trip(Fault.FORCE_LIMIT, f"contact force {force_n:.2f} N above limit "
                        f"{limit:g} N (estimate)", force_n)
        if ft_age_s <= c.ft_dropout_s and ft_pair_min_n > limit:
            return Trip(Fault.FORCE_LIMIT, f"contact force {ft_pair_min_n:.2f} N above limit "
                        f"{limit:g} N (FT300, two samples)", ft_pair_min_n)
        if not energised:
            return None
        if self._rate_high(rate_n_s > c.force_rate_limit_n_s, now, c.force_rate_debounce_s):
            return Trip(Fault.FORCE_RATE, f"contact force rising at {rate_n_s:.0f} N/s "
                        f"(limit {c.force_rate_limit_n_s:g} N/s)", rate_n_s)
        return None

    def _stopping(self, bound_n: float, v: float) -> Trip | None:
        """The stopping bound: the force now, plus what stopping the probe would add."""
        worst = bound_n + max(0.0, v) * self.stop_impedance
        limit = self.cfg.force_limit_n
        self.push_cap_a = (max(0.0, bound_n) / self.force_per_amp
                           if worst > limit - self.cfg.force_guard_band_n else math.inf)
        if worst > limit:
            return Trip(Fault.FORCE_LIMIT, f"contact force could reach {worst:.1f} N before the "
                        f"probe stops ({bound_n:.1f} N now, moving out at {v * 1000:.0f} mm/s; "
                        f"limit {limit:g} N)", worst)
        return None

    def _motion(self, now: float, x: float, v: float) -> Trip | None:
        c = self.cfg
        if x > c.travel_max_m:
            return Trip(Fault.TRAVEL, f"probe at {x * 1000:.1f} mm beyond the soft limit "
                        f"{c.travel_max_m * 1000:g} mm", x)
        if x < c.travel_min_m - c.end_zone_m:
            return Trip(Fault.TRAVEL, f"probe at {x * 1000:.1f} mm behind the soft limit "
                        f"{c.travel_min_m * 1000:g} mm", x)
        if self._too_fast(abs(v) > c.velocity_limit_m_s, now, c.velocity_debounce_s):
            return Trip(Fault.VELOCITY, f"probe speed {abs(v) * 1000:.0f} mm/s above "
                        f"{c.velocity_limit_m_s * 1000:g} mm/s", v)
        return None

    def _ft(self, now: float, residual_n: float, ft_age_s: float) -> Trip | None:
        c = self.cfg
        if ft_age_s > c.ft_dropout_s:
            return Trip(Fault.FT_DROPOUT, f"no FT300 sample for {min(ft_age_s, 99.0) * 1000:.0f}"
                        f" ms (limit {c.ft_dropout_s * 1000:g} ms)", ft_age_s, "release")
        if self._disagreeing(abs(residual_n) > c.ft_disagree_n, now, c.ft_disagree_s):
            return Trip(Fault.FT_DISAGREE, f"motor current and FT300 disagree by "
                        f"{residual_n:+.1f} N (limit {c.ft_disagree_n:g} N)", residual_n,
                        "release")
        return None

    def _deadlines(self, now: float, missed: int) -> Trip | None:
        q = self._misses
        if missed != self._missed_base:
            q.append((now, missed - self._missed_base))
            self._missed_base = missed
        while q and now - q[0][0] > 1.0:
            q.popleft()
        if q:
            burst = sum(n for _, n in q)
            if burst > self.deadline_burst:
                return Trip(Fault.DEADLINES, f"{burst} deadlines missed within 1 s "
                            f"(limit {self.deadline_burst} at {self.run_rate_hz:g} Hz)", burst)
        return None

    # --- output -------------------------------------------------------------------

    def limit_current(self, amps: float, max_a: float, *, position_m: float,
                      velocity_m_s: float, peak_a: float = 0.0,
                      motor_velocity_m_s: float = 0.0, encoder_speed_m_s: float = 0.0
                      ) -> float:
        """The current after the derating interlocks: the limit with its damping headroom,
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
        cap = max_a
        if peak_a > max_a and amps != 0.0:
            sign = math.copysign(1.0, amps)
            same = min(velocity_m_s * sign, motor_velocity_m_s * sign, encoder_speed_m_s * sign)
            if same > 0.0:
                cap = min(peak_a, max_a + self.damping_n_s_per_m * same / self.force_per_amp)
        cap = min(cap * self.derate, self.i2t_cap_a)
        if amps > self.push_cap_a and velocity_m_s > 0.0:
            amps = self.push_cap_a
        if amps > cap:
            amps = cap
        elif amps < -cap:
            amps = -cap
        c = self.cfg
        if (amps > 0.0 and position_m > c.travel_max_m - c.end_zone_m
                and velocity_m_s > c.end_zone_speed_m_s):
            amps = 0.0
        return amps


__all__ = ["Interlocks"]
