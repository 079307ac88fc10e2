"""Model-informed force control: the paper's named future work.

Feed-forward from the nominal model plus feedback on the force. The current that
would hold ``F_ref`` in steady sliding is

    I_ff = (F_ref - F_g + f_rail(v) + alpha * c v) / Kf

Here c v is the motor damping as the probe follows the moving surface, at the
estimator's surface speed v (bounded: see ``surface_speed_cap_m_s``). ``alpha`` < 1
leaves part of the damping in place as a stability margin. A guarded PID on the
FT300 corrects what the model misses; its gains follow the tissue's stiffening with
the force (:func:`scheduled`). Following a fast surface takes more current than
holding force does (at 125 mm/s the damping alone takes 58 N, all of 6 A): the
controller may ask up to ``control.transient_current_a``, and the safety layer
allows past ``control.max_current_a`` only what the damping takes at the
probe's measured speed (``Interlocks.limit_current``).
Feeding forward the nominal gearbox friction, or the estimator's friction
residual, made tracking worse in the benchmarks (docs/benchmarks.md) and is not done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..estimation.kalman import Estimate
from ..estimation.model import NominalModel
from .base import clamp
from .pid import ForcePid, PidGains

#: Feedback gains (kp A/N, ki A/(N s), kd A s/N) at SCHEDULE_REFERENCE_N: a grid search
#: on the sudden movement and breathing, docs/benchmarks.md.
DEFAULT_GAINS = PidGains(1.4, 10.0, 0.005)
SCHEDULE_REFERENCE_N = 5.0


def scheduled(gains: PidGains, force_n: float) -> PidGains:
    """The gains for holding ``force_n``: the force loop's crossover is kp Kf k / c, and
    Hertz-like tissue stiffens as F^(1/3) (k = dF/d(delta) for F ~ delta^1.5), so the
    gains scale as (F_ref / F)^(1/3) above the reference force, which keeps the
    crossover in place. Below it they stay: the FT300's noise, not the tissue, limits
    the loop there."""
    f = min(1.0, (SCHEDULE_REFERENCE_N / max(force_n, 1e-3)) ** (1.0 / 3.0))
    return PidGains(gains.kp * f, gains.ki * f, gains.kd * f)


@dataclass(slots=True)
class ModelInformed:
    model: NominalModel
    pid: ForcePid
    alpha: float = 0.6  # fraction of the motor damping fed forward (1.0 destabilises)
    name: str = "model"
    reference_gains: PidGains | None = None  # None: fixed gains (the operator's own)
    #: the fed-forward surface speed is bounded here (wiring: 80 % of the speed interlock).
    #: The fast surface-speed estimate feeds back through the probe speed: a probe driven
    #: back too fast reads as a surface moving back fast. Unbounded, that loop ran the
    #: probe past the interlock in 1 of 6 sudden movements (docs/benchmarks.md).
    surface_speed_cap_m_s: float = math.inf

    @classmethod
    def default(cls, model: NominalModel, limit: float, force_n: float,
                gains: PidGains | None = None) -> ModelInformed:
        """With ``gains`` None, the default gains scheduled for ``force_n``; given
        gains are used as they are, at every force."""
        if gains is None:
            return cls(model, ForcePid(scheduled(DEFAULT_GAINS, force_n), limit,
                                       feedback="sensor"), reference_gains=DEFAULT_GAINS)
        return cls(model, ForcePid(gains, limit, feedback="sensor"))

    def retarget(self, force_n: float) -> None:
        """A new setpoint: move along the schedule (bumplessly), if there is one."""
        if self.reference_gains is not None:
            self.pid.set_gains(scheduled(self.reference_gains, force_n))

    def feedforward(self, setpoint_n: float, est: Estimate) -> float:
        m, v = self.model, clamp(est.surface_velocity_m_s, self.surface_speed_cap_m_s)
        f = setpoint_n - m.gravity_n + m.rail_friction(v) + self.alpha * m.damping_n_s_per_m * v
        return f / m.force_per_amp

    def start(self, output_a: float, setpoint_n: float, est: Estimate) -> None:
        self.pid.start(output_a - self.feedforward(est.force_n, est), setpoint_n, est)

    def step(self, setpoint_n: float, est: Estimate, dt: float) -> float:
        fb = self.pid.step(setpoint_n, est, dt)
        return clamp(self.feedforward(self.pid.working_setpoint_n, est) + fb, self.pid.limit)
