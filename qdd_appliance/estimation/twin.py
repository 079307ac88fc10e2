"""The sensorless twin: a second estimate of the contact force, for plausibility.

Fused, the appliance doubts the FT300 with a sensorless estimate of the contact force
(current and encoder only; ``Interlocks._ft_plausible``). That twin only has to notice
a lying sensor within tens of milliseconds, so it steps at a decimated rate, and its
step is split in two halves that run on consecutive control ticks, so that no tick
pays for a whole filter step on top of the main estimator's:

- :meth:`SensorlessTwin.predict`: the prediction over the span since its last step,
  with the mean current of the span (the discretisation is exact for any step);
- :meth:`SensorlessTwin.correct`: the correction with the encoder reading taken at the
  predict tick, and the contact force projected to that tick's time.

The force it reports is one control period older than a whole step would give.

While the encoder stands still (:data:`STILL_S`), the twin holds its estimate and does
not step: the gearbox sticks, static friction takes up whatever the current does, and
current and encoder cannot see the force. Stepped there, the filter's speed state (the
status speed is noisy: 3 mm/s) crossed the sticking speed on 40 % of its steps while the
encoder did not move, each of those steps took the static friction for contact force,
and the twin walked away from the truth (issue 15's link-oversized row: 11.4 N against
a 5 N FT300, FT_DISAGREE on a healthy sensor).

The hold alone was not enough: held at 5 N the tissue relaxes and the probe creeps in
by stick-slip (slides of one encoder count at 5-10 mm/s, every 50-200 ms), so the
encoder rarely stood still for STILL_S, and in the 60 ms after each slide the twin still
stepped around a stuck motor. Its friction is an input at its own speed state
(``gear_friction``, Coulomb smoothed over 2 mm/s: 1500 N per m/s near zero), against a
motor damping of 464 N s/m that settles within a step (0.8 ms against 2 ms): explicit,
the step overshoots zero, the friction flips sign, and the speed state chattered at
+/-6 mm/s, in the sliding regime, while the status read zero; near zero the smoothed
friction is also smaller than the stuck gearbox's static one. Each slide's stop left the
difference in the contact force (+0.1-0.5 N a slide, always up, as the creep is always
in), and the twin read up to 5.7 N above the FT300 in holds of 15 s against a 6.25 N
allowance. So :class:`TwinFilter`'s step lets friction stop the motor but not reverse
it, as the plant's physics does: a step that would reverse the speed state or end it
below the sticking speed is a step in which the gearbox sticks. It runs in the sticking
regime (the friction residual free), its friction input the one that holds the motor
still over the step, up to the Coulomb band; beyond the band the motor breaks away with
the static friction exactly overcome. The speed state then stays still with the motor,
and the residual, not the contact force, takes the static friction. The same holds stay
3.2 N or more inside the allowance (24 holds of 15 s; 3.6 N in 60 s), and a dead FT300
after a hold still trips in 61-91 ms, the true force peaking at 9.5-11.6 N
(docs/safety.md). A sliding motor is unchanged (no reversal, above the sticking speed).
A steady-state (fixed-gain) twin was tried and refused: the gearbox sticks and slides at
every breathing turnaround, and the filter's gain passes through a transient of about
50 steps each time that a fixed gain per regime does not have (the twin then read
10 N where the FT300 read 4.9 N, and tripped a healthy run).
"""

from __future__ import annotations

import math

from .discrete import N_STATES, STICKING, BeltModel, EstimatorTuning, Step, V
from .kalman import ForceEstimator
from .model import NominalModel

#: the encoder unmoved this long (its quantum, 0.1 degree, is 0.084 mm of belt: 56 ms at
#: the sticking speed): the gearbox sticks, and the twin holds its estimate (module)
STILL_S = 0.06
SHADOW_RATE_HZ = 500.0  # the twin steps at about this rate (every 2nd tick at 1 kHz; every
#   tick at the paper's 142.8 Hz, where 14 ms steps made it part from the FT300)


def twin_every(rate_hz: float) -> int:
    """Control ticks per twin step at a loop rate of ``rate_hz``."""
    return max(1, round(rate_hz / SHADOW_RATE_HZ))


class TwinFilter(ForceEstimator):
    """The twin's filter: the estimator's, with a step in which friction can stop the
    motor but not reverse it (module). The twin runs no split phase."""

    def _step(self, dt: float, regime: int) -> Step:
        s = self.discrete.step(dt, regime)
        v = self._xf.item(V)
        v_next = s.g[V].dot(self._z).item()
        if v_next * v < 0.0 or abs(v_next) < self.tuning.stick_speed_m_s:
            # the gearbox sticks: its friction is what holds the motor still over the
            # step, up to the static limit; beyond that it breaks away, the static
            # friction exactly overcome
            s = self.discrete.step(dt, STICKING)
            u = self._u
            u[1, 0] = 0.0
            gain = s.g.item(V, N_STATES + 1)  # the end speed per newton of friction
            hold = -s.g[V].dot(self._z).item() / gain
            band = self.model.gear_coulomb_n
            u[1, 0] = max(-band, min(band, hold))
        return s


class SensorlessTwin:
    """See the module. :attr:`force_n` is the latest estimate (nan until there is one)."""

    def __init__(self, model: NominalModel, belt: BeltModel, tuning: EstimatorTuning) -> None:
        self.filter = TwinFilter(
            model, belt_stiffness_n_per_m=belt.belt_stiffness_n_per_m,
            belt_damping_n_s_per_m=belt.belt_damping_n_s_per_m,
            rail_viscous_n_s_per_m=belt.rail_viscous_n_s_per_m,
            current_tau_s=belt.current_tau_s, speed_filter_tau_s=belt.speed_filter_tau_s,
            tuning=tuning, fused=False)
        self.force_n = math.nan
        self._x_seen = math.nan  # the encoder's last reading, and how long it has stood
        self._still_s = 0.0
        #: the encoder reading and the current in force at the predict tick
        self._pending: tuple[float, float, float] | None = None

    @property
    def pending(self) -> bool:
        """A prediction waits for its correction (the next tick's half)."""
        return self._pending is not None

    def prepare(self, period_s: float) -> int:
        return self.filter.prepare(period_s)

    def restart(self, t: float) -> None:
        self.filter.restart(t)
        self.force_n = math.nan
        self._pending = None
        self._x_seen, self._still_s = math.nan, 0.0

    def predict(self, mean_current_a: float, span_s: float, position_m: float,
                velocity_m_s: float, current_a: float) -> None:
        """The first half: predict over ``span_s``; keep the encoder reading and the
        current in force now (``current_a``) for :meth:`correct`."""
        f = self.filter
        if position_m != self._x_seen:
            self._x_seen, self._still_s = position_m, 0.0
        else:
            self._still_s += span_s
        if self._still_s >= STILL_S and f.initialised:
            return  # nothing to learn: the gearbox sticks, the force is not seen (module)
        if not f.initialised:
            f.update_encoder(position_m, velocity_m_s)  # initialises it here
            return
        f.advance(mean_current_a, span_s)
        self._pending = (position_m, velocity_m_s, current_a)

    def correct(self, ahead_s: float) -> float:
        """The second half: correct with the kept encoder reading; the force ``ahead_s``
        later with the kept current in force."""
        if self._pending is not None:
            x, v, current_a = self._pending
            self._pending = None
            self.filter.correct_encoder(x, v)
            self.force_n = self.filter.force_ahead(current_a, ahead_s)
        return self.force_n


__all__ = ["SHADOW_RATE_HZ", "SensorlessTwin", "TwinFilter", "twin_every"]
