"""The appliance's own motion outside force control: the approach to the surface (a speed
loop that declares contact once the force stays above the threshold), and the release
(the setpoint ramped down, then a retract or zero current). A mixin of
:class:`~.core.Appliance`: the attributes below are the appliance's."""

from __future__ import annotations

from ..clock import Clock
from ..config.app import AppConfig
from ..control.base import ForceController, clamp
from ..estimation.kalman import Estimate
from ..estimation.model import NominalModel
from ..hardware.driver import AkMotor
from ..safety.machine import SafetyMachine

CONTACT_DWELL_S = 0.05  # the filtered force above threshold this long declares contact
#   (single FT300 samples are too noisy: at 0.6 N noise, three in a row above 0.5 N
#   happen by chance in free air within a second)
APPROACH_ACCEL = 0.05  # m/s^2, ramp of the approach speed
APPROACH_GAIN = 200.0  # N per m/s of speed error
APPROACH_KI = 4000.0  # N per m of position lag (the integral carries the damping load)


class Motion:
    cfg: AppConfig
    clock: Clock
    controller: ForceController
    machine: SafetyMachine
    model: NominalModel
    motor: AkMotor
    setpoint_n: float
    _controlling: bool
    _release_from_n: float
    _speed_int: float
    _speed_ref: float
    _touch_time: float
    _v: float
    _x: float

    def _approach(self, now: float, dt: float, est: Estimate) -> float:
        c, s = self.cfg.control, self.cfg.safety
        if self._touching(now, est):
            self.machine.contact(now, est.force_n)
            self.controller.start(self._last_current(), self.setpoint_n, est)
            self._controlling = True
            return self.controller.step(self.setpoint_n, est, dt)
        if self._x >= s.travel_max_m - s.end_zone_m:
            self.machine.begin_release(now, "no surface within the soft travel: retracting",
                                       retract=True)
            self._release_from_n = 0.0
            self._begin_approach()
            return 0.0
        return self._speed_current(c.approach_speed_m_s, dt)

    def _touching(self, now: float, est: Estimate) -> bool:
        if est.force_n < self.cfg.control.contact_threshold_n:
            self._touch_time = now
        return now - self._touch_time >= CONTACT_DWELL_S

    def _release_start(self) -> float:
        """The setpoint a release ramps down from: the current one, in contact."""
        return self.setpoint_n if self._controlling else 0.0

    def _release(self, now: float, dt: float, est: Estimate) -> float:
        """Ramp the force setpoint down; then retract (if asked) or zero, then STANDBY."""
        m, s, c = self.machine, self.cfg.safety, self.cfg.control
        elapsed = now - m.since
        if elapsed > s.release_timeout_s:
            self._controlling = False
            m.released(now, "release timed out: zero current")
            return 0.0
        target = self._release_from_n - s.release_rate_n_s * elapsed
        if self._controlling and target > c.contact_threshold_n:
            return self.controller.step(target, est, dt)
        if self._controlling:  # the ramp is done: let go
            self._controlling = False
            self._begin_approach()
        if not m.retract:
            m.released(now, "released")
            return 0.0
        if self._x <= s.travel_min_m + s.end_zone_m:
            m.released(now, "retracted")
            return 0.0
        return self._speed_current(-c.approach_speed_m_s, dt)

    def _begin_approach(self) -> None:
        self._speed_ref = 0.0
        self._speed_int = 0.0
        self._touch_time = self.clock.now()

    def _last_current(self) -> float:
        last = self.motor.last_command_current_a
        return 0.0 if last is None else last

    def _speed_current(self, speed: float, dt: float) -> float:
        """Move at ``speed`` (signed): friction/gravity feed-forward + speed PI, the
        speed reference ramped so the probe's inertia does not look like contact."""
        step = APPROACH_ACCEL * dt
        self._speed_ref = max(self._speed_ref - step, min(self._speed_ref + step, speed))
        m = self.model
        sign = 1.0 if speed >= 0 else -1.0
        ff_n = sign * (m.gear_coulomb_n + m.rail_coulomb_n) - m.gravity_n
        err = self._speed_ref - self._v
        self._speed_int = max(-10.0, min(10.0, self._speed_int + APPROACH_KI * err * dt))
        i = (ff_n + APPROACH_GAIN * err + self._speed_int) / m.force_per_amp
        return clamp(i, self.cfg.control.max_current_a)


__all__ = ["APPROACH_ACCEL", "APPROACH_GAIN", "APPROACH_KI", "CONTACT_DWELL_S", "Motion"]
