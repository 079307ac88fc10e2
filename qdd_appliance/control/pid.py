"""The appliance's force PID.

It adds to a plain PID: anti-windup (the integrator never holds more than the
output can use), the derivative on the filtered measurement (no derivative kick),
an output limit, a ramp limit on the setpoint, and bumpless changes of gains and
setpoint (the integrator absorbs the jump in the proportional term).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..estimation.kalman import Estimate
from .base import clamp


@dataclass(slots=True)
class PidGains:
    kp: float  # A/N
    ki: float  # A/(N s)
    kd: float  # A s/N


SENSOR_STALE_S = 0.03  # three FT300 sample periods
SETPOINT_RATE_N_S = 20.0  # how fast the working setpoint may move (N/s)


@dataclass(slots=True)
class ForcePid:
    gains: PidGains
    limit: float  # |output| bound (A)
    d_filter_s: float = 0.004
    setpoint_rate_n_s: float = SETPOINT_RATE_N_S
    name: str = "pid"
    feedback: str = "estimate"  # "estimate" (Kalman), "sensor" (latest FT300 sample), or
    # "mixed": P and D on the Kalman estimate (smooth), I on the FT300 (unbiased)
    integral: float = 0.0  # in amps
    _sp: float = math.nan  # the ramped working setpoint
    _last_meas: float | None = None
    _d: float = 0.0
    _pending: PidGains | None = field(default=None)

    def measurement(self, est: Estimate) -> float:
        if self.feedback == "sensor" and _fresh(est):
            return est.measured_force_n
        return est.force_n

    def _integral_measurement(self, est: Estimate) -> float:
        if self.feedback in ("sensor", "mixed") and _fresh(est):
            return est.measured_force_n
        return est.force_n

    def start(self, output_a: float, setpoint_n: float, est: Estimate) -> None:
        meas = self.measurement(est)
        self._sp = meas  # ramp from where we are toward the setpoint
        self.integral = output_a - self.gains.kp * (self._sp - meas)
        self._last_meas = meas
        self._d = 0.0

    @property
    def working_setpoint_n(self) -> float:
        """The ramped setpoint the loop works to now (nan before the first step)."""
        return self._sp

    @property
    def next_gains(self) -> PidGains:
        """The gains from the next step on: a pending set's, else the ones in force."""
        return self._pending or self.gains

    def set_gains(self, gains: PidGains) -> None:
        """Bumpless: applied at the next step, with the integrator rebalanced."""
        self._pending = gains

    def step(self, setpoint_n: float, est: Estimate, dt: float) -> float:
        meas = self.measurement(est)
        if math.isnan(self._sp):
            self._sp = meas
        step = self.setpoint_rate_n_s * dt
        self._sp += clamp(setpoint_n - self._sp, step)
        err = self._sp - meas
        if self._pending is not None:  # keep kp*err + integral continuous
            self.integral += (self.gains.kp - self._pending.kp) * err
            self.gains, self._pending = self._pending, None
        if self._last_meas is not None and dt > 0:
            raw = -(meas - self._last_meas) / dt
            self._d += (raw - self._d) * dt / (self.d_filter_s + dt)
        self._last_meas = meas
        g = self.gains
        p_term, d_term = g.kp * err, g.kd * self._d
        self.integral += g.ki * (self._sp - self._integral_measurement(est)) * dt
        hi = self.limit - p_term - d_term
        lo = -self.limit - p_term - d_term
        self.integral = min(max(self.integral, lo), hi)
        return clamp(p_term + self.integral + d_term, self.limit)


def _fresh(est: Estimate) -> bool:
    """A sensor sample recent enough to act on. A stale one (the FT300 has stopped) must
    not be integrated: the estimate, which carries on from current and encoder, stands
    in until the safety layer's dropout interlock decides."""
    return (math.isfinite(est.measured_force_n)
            and est.t - est.measured_force_t <= SENSOR_STALE_S)
