"""The interlocks' checks, one method each, on plain values and the time: a mixin of
:class:`~.interlocks.Interlocks`, which runs them in order each tick (its module has the
table of what each watches and does). Each returns a :class:`~.faults.Trip` or None and
keeps its own debounce; none allocates on a good tick."""

from __future__ import annotations

import math
from collections import deque

from ..protocol import MotorStatus
from .faults import Fault, Trip
from .limits import SafetyConfig
from .thermal import I2t

#: a driver board colder than this is not in a clinic: its temperature reading is broken
TEMP_PLAUSIBLE_MIN_C = -20.0
#: the motor's reported current may stray from the command by this much (the firmware's
#: current loop saturates at speed, against back-EMF)...
CURRENT_BAND_A = 2.0
CURRENT_BAND_FRACTION = 0.5  # ...plus this share of the command...
CURRENT_MISMATCH_S = 0.05  # ...for at most this long
#: the status frame's speed may stray from the encoder's progress (over the last ~10 ms:
#: 5 ms of lag, 0.1-degree position counts) by this much: the rotor rings on the belt at
#: contact (~13 Hz), which the window averages and lags (measured in real time at 250 Hz:
#: -109 mm/s reported against 15 mm/s of progress at a contact). A plausibility check,
#: for gross lies...
SPEED_BAND_M_S = 0.15
SPEED_BAND_FRACTION = 0.5  # ...plus this share of the faster of the two...
SPEED_MISMATCH_S = 0.010  # ...for at most this long (the estimator takes the speed)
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


class Held:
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

class Checks:
    """The checks (see the module); the state they keep is the interlocks'."""

    cfg: SafetyConfig
    i2t: I2t
    derate: float
    warnings: Fault
    i2t_cap_a: float
    push_cap_a: float
    force_per_amp: float
    stop_impedance: float
    deadline_burst: int
    run_rate_hz: float
    _lying: Held
    _current_off: Held
    _speed_off: Held
    _in_contact: Held
    _off_track: Held
    _rate_high: Held
    _too_fast: Held
    _disagreeing: Held
    _frozen_key: tuple[float, float, float, float] | None
    _frozen_since: float
    _misses: deque[tuple[float, int]]
    _model_lp: float
    _ft_lp: float
    _lp_t: float
    _missed_base: int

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

    def _speed(self, now: float, status_m_s: float, encoder_m_s: float) -> Trip | None:
        """The status frame's speed against the encoder's progress: a board that reports
        the probe moving while its position stands still (or the reverse) is not to be
        trusted with anything else it reports."""
        band = SPEED_BAND_M_S + SPEED_BAND_FRACTION * max(abs(status_m_s), abs(encoder_m_s))
        off = not math.isfinite(status_m_s) or abs(status_m_s - encoder_m_s) > band
        if self._speed_off(off, now, SPEED_MISMATCH_S):
            return Trip(Fault.MOTOR_ERROR, f"motor reports {status_m_s * 1000:.0f} mm/s while "
                        f"its position moves at {encoder_m_s * 1000:.0f} mm/s (more than "
                        f"{band * 1000:.0f} mm/s apart for {SPEED_MISMATCH_S * 1000:.0f} ms): "
                        "its status is implausible", status_m_s)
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
        side = ("beyond" if x > c.travel_max_m
                else "behind" if x < c.travel_min_m - c.end_zone_m else "")
        if side:
            soft = c.travel_max_m if side == "beyond" else c.travel_min_m
            return Trip(Fault.TRAVEL, f"probe at {x * 1000:.1f} mm {side} the soft limit "
                        f"{soft * 1000:g} mm", x)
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

__all__ = ["CONSISTENCY_DEBOUNCE_S", "CONSISTENCY_FRACTION", "CONSISTENCY_SETTLE_S",
           "CONSISTENCY_TAU_S", "CURRENT_BAND_A", "CURRENT_BAND_FRACTION",
           "CURRENT_MISMATCH_S", "STATUS_SURPLUS_LIMIT", "TEMP_PLAUSIBLE_MIN_C",
           "TRACKING_SETTLE_S", "Checks", "Held"]
