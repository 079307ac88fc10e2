"""The estimator's model, discretised: transition, input and noise matrices per step.

Shared by the production filter (:mod:`.kalman`), the steady-state twin (:mod:`.twin`)
and the filterpy reference (:mod:`.reference`), so the three believe the same model.
The state and its equations are in :mod:`.kalman`'s docstring.

The velocity mode is stiff (c/M is about 1200 1/s), so the transition matrix is the
exact matrix exponential of the augmented system for the step. Computing one costs
about a hundred microseconds, so :class:`Discretiser` caches them per step (quantised
to ``DT_QUANTUM_S``) and regime, and :meth:`Discretiser.prepare` fills the cache for a
loop rate before the loop starts: the control path then only looks matrices up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import NominalModel

P, V, E, VP, FC, FR, I, VF = range(8)  # noqa: E741 (I is the current state)
N_STATES = 8
N_INPUTS = 3  # I_cmd, f_gear(v), F_g - f_rail(vp)
DT_QUANTUM_S = 5e-5
SLIDING, STICKING, FAST = 0, 1, 2  # the friction regimes (ForceEstimator._regime)
REGIMES = (SLIDING, STICKING, FAST)
#: prepare() fills the cache for steps from this many periods ...
PREPARE_FROM_PERIODS = 0.5
#: ... to this many (a longer step means the loop stalled; the status timeout is near)
PREPARE_TO_PERIODS = 4.0


@dataclass(frozen=True, slots=True)
class EstimatorTuning:
    contact_force_rate_n: float = 3.0  # random-walk density of Fc (N / sqrt(s))
    residual_slide_tau_s: float = 1e9  # Fr decay while sliding, fused (the error persists)
    residual_sensorless_tau_s: float = 0.05  # Fr decay while sliding, no FT300 to anchor it
    residual_slide_n: float = 3.0  # Fr driving noise while sliding (N / sqrt(s))
    residual_stick_n: float = 300.0  # Fr driving noise while sticking (N / sqrt(s)): while the
    # gearbox sticks, a change in the motor's force balance is far more likely to be static
    # friction taking up the slack than the load changing
    stick_speed_m_s: float = 0.0015  # below this the gearbox may be stuck
    # Above fast_speed_m_s the gearbox slides for sure (breathing moves the probe at
    # 15 mm/s at most), so its friction is known and a change in the motor's force balance
    # is the contact force moving: the force's random walk is faster, the residual's slower.
    # (10 and 0.5 held the sudden movement as well, but a motor 5 % stronger than believed
    # then rang the loop into the force-rate interlock: the K_t error reaches the force.)
    fast_speed_m_s: float = 0.06
    contact_force_rate_fast_n: float = 6.0
    residual_fast_n: float = 1.0
    position_noise_m: float = 5e-5  # encoder: 0.1 deg quantum / sqrt(12) at 48 mm
    velocity_noise_m_s: float = 3e-3  # status speed quantum, filter lag, unmodelled dynamics
    ft_noise_n: float = 0.56  # the FT300 channel as calibrated (sensor + arm vibration)
    # Surface speed for the controller's feed-forward: the smooth tracker, blended (with
    # surface_model) toward the probe speed corrected by the force rate,
    # v_p - dFc/dt / k_tissue, while the force moves faster than sudden_rate_n_s. The fast
    # estimate alone costs breathing RMSE; blended, it only acts on sudden movements.
    surface_model: bool = True
    tissue_stiffness_n_per_m: float = 500.0  # local, for the surface-speed estimate
    force_rate_filter_s: float = 0.06
    sudden_rate_n_s: float = 10.0  # force rate at which the fast estimate takes over fully
    motion_bandwidth_hz: float = 0.5  # surface-speed tracker (see motion.py): well below the
    motion_lead: float = 0.0  # force loop's crossover, or its feed-forward closes a loop
    innovation_gate: float = 8.0  # FT samples beyond this many sigmas are refused...
    gate_resync: int = 3  # ...unless this many in a row are: then the filter was wrong


#: the states an estimate reads, projected (rows of ``Step.g``), in this order
PROJECTED = (P, E, FC, V, VP, FR)


@dataclass(frozen=True, slots=True)
class Step:
    """One step's matrices: x' = f x + bd u, P' = f P f^T + q. For the control path the
    same in the shapes it multiplies by: ``g`` = [f | bd] (times [x; u]), ``ft`` = f^T
    (contiguous), ``g6`` = the PROJECTED rows of ``g``."""

    f: np.ndarray
    bd: np.ndarray
    q: np.ndarray
    g: np.ndarray
    ft: np.ndarray
    g6: np.ndarray
    g6x: np.ndarray  # g6's state columns (contiguous): the projection's response to x
    #: g6's two friction-input columns, as floats (the split phase's scalar projection)
    g6u: tuple[float, ...]
    q_fc: float  # q's contact-force entry


@dataclass(frozen=True, slots=True)
class BeltModel:
    """The physical constants of the estimator's model beyond the nominal model."""

    belt_stiffness_n_per_m: float = 2013.8
    belt_damping_n_s_per_m: float = 2.0
    rail_viscous_n_s_per_m: float = 2.0
    current_tau_s: float = 2e-4
    speed_filter_tau_s: float = 5e-4


def quantise(dt: float) -> float:
    """The step a real-time loop's jittering dt is discretised at (a bounded cache)."""
    return max(DT_QUANTUM_S, round(dt / DT_QUANTUM_S) * DT_QUANTUM_S)


#: the caches of the last SHARED_MODELS models, by (model, belt, tuning, fused): every
#: appliance of a process on the same model (a bench's trials, the fault matrix's rows,
#: the sensorless twin of a sensorless filter) looks up the same matrices instead of
#: computing them again at its boot (a Step's arrays are read-only)
SHARED_MODELS = 8
_shared: dict[tuple[NominalModel, BeltModel, EstimatorTuning, bool],
              dict[tuple[int, int], Step]] = {}


class Discretiser:
    """Discrete matrices for the model, cached per (quantised step, regime), the cache
    shared with every Discretiser of the same model in the process."""

    def __init__(self, model: NominalModel, belt: BeltModel, tuning: EstimatorTuning, *,
                 fused: bool) -> None:
        self.model, self.belt, self.tuning, self.fused = model, belt, tuning, fused
        key = (model, belt, tuning, fused)
        cache = _shared.pop(key, None)  # (popped and put back: the newest is last)
        if cache is None:
            cache = {}
            while len(_shared) >= SHARED_MODELS:
                del _shared[next(iter(_shared))]
        _shared[key] = self._cache = cache

    def step(self, dt: float, regime: int) -> Step:
        """The matrices for a step of ``dt`` (quantised) in ``regime``."""
        key = (round(dt / DT_QUANTUM_S), regime)
        cached = self._cache.get(key)
        if cached is None:
            cached = self._cache[key] = self._compute(quantise(dt), regime)
        return cached

    def prepare(self, period_s: float) -> int:
        """Fill the cache for a loop of ``period_s`` (steps of 0.5 to 4 periods, every
        regime); returns how many matrices it computed (none if another Discretiser of
        the model already did)."""
        lo = max(1, round(PREPARE_FROM_PERIODS * period_s / DT_QUANTUM_S))
        hi = round(PREPARE_TO_PERIODS * period_s / DT_QUANTUM_S)
        before = len(self._cache)
        for k in range(lo, hi + 1):
            for regime in REGIMES:
                self.step(k * DT_QUANTUM_S, regime)
        return len(self._cache) - before

    def continuous(self, regime: int) -> tuple[np.ndarray, np.ndarray]:
        """The continuous-time (A, B) of the model in ``regime``."""
        m, b = self.model, self.belt
        mm, mp = m.reflected_mass_kg, m.probe_mass_kg
        kb, cb = b.belt_stiffness_n_per_m, b.belt_damping_n_s_per_m
        a = np.zeros((N_STATES, N_STATES))
        bb = np.zeros((N_STATES, N_INPUTS))
        a[P, V] = 1.0
        a[V, V] = -(m.damping_n_s_per_m + cb) / mm
        a[V, VP] = cb / mm
        a[V, E] = -kb / mm
        a[V, FR] = -1.0 / mm
        a[V, I] = m.force_per_amp / mm
        bb[V, 1] = -1.0 / mm
        a[E, V], a[E, VP] = 1.0, -1.0
        a[VP, E], a[VP, V] = kb / mp, cb / mp
        a[VP, VP] = -(cb + b.rail_viscous_n_s_per_m) / mp
        a[VP, FC] = -1.0 / mp
        bb[VP, 2] = 1.0 / mp
        a[I, I], bb[I, 0] = -1.0 / b.current_tau_s, 1.0 / b.current_tau_s
        if b.speed_filter_tau_s > 0:
            a[VF, V], a[VF, VF] = 1.0 / b.speed_filter_tau_s, -1.0 / b.speed_filter_tau_s
        if regime != STICKING:
            t = self.tuning
            a[FR, FR] = -1.0 / (t.residual_slide_tau_s if self.fused
                                else t.residual_sensorless_tau_s)
        return a, bb

    def _compute(self, dt: float, regime: int) -> Step:
        from scipy.linalg import expm  # here: importing scipy costs 0.2 s, only a loop needs it

        a, bb = self.continuous(regime)
        n = N_STATES
        aug = np.zeros((n + N_INPUTS, n + N_INPUTS))
        aug[:n, :n], aug[:n, n:] = a, bb
        e = expm(aug * dt)
        f, bd = np.ascontiguousarray(e[:n, :n]), np.ascontiguousarray(e[:n, n:])
        tn = self.tuning
        q = np.zeros((n, n))
        fc_rate = tn.contact_force_rate_fast_n if regime == FAST else tn.contact_force_rate_n
        q[FC, FC] = fc_rate ** 2 * dt
        fr = (tn.residual_stick_n if regime == STICKING else tn.residual_fast_n
              if regime == FAST else tn.residual_slide_n)
        q[FR, FR] = fr ** 2 * dt
        q[I, I] = 1e-4 * dt  # the current loop is well known
        q[VP, VP] = (0.05 ** 2) * dt  # unmodelled probe-side forces (m/s per sqrt(s))
        g = np.ascontiguousarray(np.hstack([f, bd]))
        g6 = np.ascontiguousarray(g[list(PROJECTED), :])
        step = Step(f, bd, q, g, np.ascontiguousarray(f.T), g6,
                    np.ascontiguousarray(g6[:, :n]),
                    (*g6[:, n + 1].tolist(), *g6[:, n + 2].tolist()), float(q[FC, FC]))
        for arr in (step.f, step.bd, step.q, step.g, step.ft, step.g6, step.g6x):
            arr.flags.writeable = False
        return step


__all__ = [
    "DT_QUANTUM_S",
    "FAST",
    "FC",
    "FR",
    "N_INPUTS",
    "N_STATES",
    "PROJECTED",
    "REGIMES",
    "SLIDING",
    "STICKING",
    "VF",
    "VP",
    "BeltModel",
    "Discretiser",
    "E",
    "EstimatorTuning",
    "I",
    "P",
    "Step",
    "V",
    "quantise",
]
