"""The force estimator's filter core: its state and covariance on preallocated arrays,
its regimes and inputs, and the linear algebra of one prediction and one encoder
correction. :class:`~.lagged.LaggedFilter` adds the FT300's lagged innovation, and
:class:`~.kalman.ForceEstimator` (whose module describes the model) the timing, the split
phase and the outputs. :mod:`.reference` overrides the three linear algebra steps
(``_predict``, ``_correct_encoder``, ``_correct_ft``) with filterpy's."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from . import kernels as kn
from .discrete import (
    FAST,
    N_STATES,
    PROJECTED,
    SLIDING,
    STICKING,
    VF,
    VP,
    BeltModel,
    Discretiser,
    E,
    EstimatorTuning,
    Step,
    V,
)
from .discrete import P as PP
from .model import NominalModel
from .motion import MotionTracker

PROGRESS_SPAN_S = 0.010  # the encoder progress that confirms fast sliding (and headroom)
PROGRESS_TICKS = 11  # 10 ms at 1 kHz; at slower rates the span is longer: only slower to agree
HISTORY = 256  # the sensor predictions kept for the FT300's lagged innovation


class FilterCore:
    """The filter's state (see the module). :attr:`x` (8x1) and :attr:`P` (8x8) are
    updated in place; read them, never rebind them."""

    def __init__(self, model: NominalModel, *, belt_stiffness_n_per_m: float = 2013.8,
                 belt_damping_n_s_per_m: float = 2.0, rail_viscous_n_s_per_m: float = 2.0,
                 current_tau_s: float = 2e-4, speed_filter_tau_s: float = 5e-4,
                 tuning: EstimatorTuning | None = None, fused: bool = True) -> None:
        self.model = model
        self.tuning = t = tuning or EstimatorTuning()
        self.belt = BeltModel(belt_stiffness_n_per_m, belt_damping_n_s_per_m,
                              rail_viscous_n_s_per_m, current_tau_s, speed_filter_tau_s)
        self.k_belt, self.c_belt = belt_stiffness_n_per_m, belt_damping_n_s_per_m
        self._fused = fused
        self._gravity_n = model.gravity_n
        self.discrete = Discretiser(model, self.belt, t, fused=fused)
        self._iv = VF if speed_filter_tau_s > 0 else V  # the status speed's state
        self._r_pos, self._r_vel = t.position_noise_m ** 2, t.velocity_noise_m_s ** 2
        self._r_ft = t.ft_noise_n ** 2
        self._init_buffers()
        self._init_split_phase()
        self._last_fc = 0.0  # the last estimate's contact force
        self._history: deque[tuple[float, float, float]] = deque(maxlen=HISTORY)
        self.t = 0.0
        self.initialised = False
        self.measured_force_n = math.nan
        self.measured_force_t = -math.inf
        self.ft_rejected = 0
        self._stretch0 = 0.0
        self._fc_prev = math.nan
        self._fc_rate = 0.0
        self.motion = MotionTracker(bandwidth_hz=t.motion_bandwidth_hz, lead=t.motion_lead)
        self._gated_in_row = 0
        self._positions: deque[tuple[float, float]] = deque(maxlen=PROGRESS_TICKS)  # (t, x)

    def _init_buffers(self) -> None:
        """The filter's preallocated arrays (the control path allocates none)."""
        h = np.zeros(N_STATES)  # the FT300 reads the belt side: Fb
        h[E], h[V], h[VP] = self.k_belt, self.c_belt, -self.c_belt
        self._h = h
        # [x; u] in one buffer, so one product with [f | bd] predicts the state
        self._z = np.zeros((N_STATES + 3, 1))
        self.x = self._z[:N_STATES]
        self._u = self._z[N_STATES:]
        self.P = np.eye(N_STATES)
        self._xf = self.x.reshape(-1)  # flat views, for scalar reads and the kernels
        self._zf = self._z.reshape(-1)
        self._tx = np.zeros((N_STATES, 1))
        self._txf = self._tx.reshape(-1)
        self._tp = np.zeros((N_STATES, N_STATES))
        self._ph = np.zeros((N_STATES, 2))
        self._k = np.zeros((N_STATES, 2))
        self._x6 = np.zeros(len(PROJECTED))

    def _init_split_phase(self) -> None:
        """What the split phase keeps from one tick's finish() to the next tick."""
        self._pp = np.eye(N_STATES)  # split phase: the next tick's predicted covariance
        self._period_key: int | None = None  # split phase: the nominal step, quantised
        self._ahead: int | None = None  # the regime _pp and the gain were prepared for
        self._prepped = False  # this tick's covariance came from _pp, the gain is ready
        self._pending_p = False  # the state is corrected; the covariance waits for finish()
        self._deferred: list[tuple[float, float]] = []  # FT300 samples for finish()
        # split phase, the state's side (finish() prepares, the next tick only reads):
        self._xnext = np.zeros(N_STATES)  # the next tick's predicted state
        self._next_a = math.nan  # the current that prediction assumed over its interval
        #: the prepared projection, its response to y, the variances ... (kernels.project)
        self._proj_out = np.zeros(30)
        self._proj: tuple[float, ...] = ()  # _proj_out as floats, and the regime (_prepare)
        self._cols: tuple[float, ...] = ()  # the projection's response to the friction inputs
        self._proj_a = math.nan  # the current the prepared projection assumed
        self._fast = False  # this tick runs on what finish() prepared
        self._y0 = self._y1 = 0.0  # this tick's encoder innovation (position, speed)
        self._pending_x = False  # the state's correction waits for finish()
        self._ok = True  # the prepared state and covariance are finite

    @property
    def motor_speed_m_s(self) -> float:
        """The filter's belt speed at the motor (m/s), at :attr:`t`."""
        return self._xf.item(V)

    @property
    def fused(self) -> bool:
        return self._fused

    @fused.setter
    def fused(self, value: bool) -> None:
        if value != self._fused:
            self._fused = value
            self.discrete = Discretiser(self.model, self.belt, self.tuning, fused=value)

    def prepare(self, period_s: float) -> int:
        """Compute the matrices a loop of ``period_s`` needs, before it runs."""
        return self.discrete.prepare(period_s)

    def restart(self, t: float) -> None:
        """Forget everything; the next encoder reading initialises the filter at ``t``."""
        self.t, self.initialised = t, False
        self._ahead, self._prepped, self._pending_p = None, False, False
        self._fast = self._pending_x = False
        self._next_a = self._proj_a = math.nan
        self._deferred.clear()
        self._history.clear()
        self._positions.clear()
        self._fc_prev, self._fc_rate = math.nan, 0.0

    def reset(self, t: float, position_m: float, velocity_m_s: float = 0.0) -> None:
        """Start at rest in equilibrium: the belt carries the probe's weight, no contact."""
        g = self.model.gravity_n
        self.x[:] = 0.0
        self.x[PP, 0], self.x[V, 0], self.x[VF, 0] = position_m, velocity_m_s, velocity_m_s
        self.x[E, 0] = -g / self.k_belt
        self._stretch0 = -g / self.k_belt  # the probe sits where the encoder says, at start
        self.P[:] = np.diag([1e-8, 1e-6, (1.0 / self.k_belt) ** 2, 1e-4, 1.0, 4.0, 0.01, 1e-6])
        self.t = t
        self.initialised = True
        self._ahead, self._prepped, self._pending_p = None, False, False
        self._fast = self._pending_x = False
        self._next_a = self._proj_a = math.nan
        self._history.clear()
        self._positions.clear()

    def _regime(self, v: float) -> int:
        """Sliding, maybe stuck, or sliding fast (friction known for sure). Fast
        needs the encoder's own progress to agree: a frozen status that repeats a speed
        while its position stands still must not make the contact force jumpy. And only
        when fused: without the FT300 nothing anchors a faster-moving force, and the
        sensorless mode's dither swings the rotor's speed past the threshold anyway
        (sensorless at 10 N: 0.94 N estimator RMSE with it, 0.21 N without)."""
        a = abs(v)
        t = self.tuning
        if a < t.stick_speed_m_s:
            return STICKING
        if (self._fused and a > t.fast_speed_m_s
                and self.progress_speed() * math.copysign(1.0, v) > t.fast_speed_m_s / 2):
            return FAST
        return SLIDING

    def _set_input(self, current_a: float, v: float, vp: float) -> None:
        m, u = self.model, self._u
        u[0, 0] = current_a
        u[1, 0] = m.gear_friction(v)
        u[2, 0] = self._gravity_n - m.rail_friction(vp)

    def _predict(self, s: Step) -> None:
        """x = f x + bd u; P = f P f^T + q (u already set; kernels.py)."""
        kn.predict(s.g, self._zf, self._xf, s.f, self.P, s.q, self._txf, self._tp)

    def _correct_encoder(self, position_m: float, velocity_m_s: float) -> None:
        """The Kalman update with the encoder's position and speed (a 2x2 innovation,
        inverted in scalars); P symmetric by construction, K P H^T being so."""
        kn.correct_encoder(self._xf, self.P, self._k, self._ph, self._iv, self._r_pos,
                           self._r_vel, position_m, velocity_m_s)

    def _encoder_gain(self, p: np.ndarray) -> None:
        """The encoder's gain K (into _k) and P H^T (into _ph) for covariance ``p``."""
        kn.encoder_gain(p, self._iv, self._r_pos, self._r_vel, self._ph, self._k)

    def _correct_state(self, position_m: float, velocity_m_s: float) -> None:
        """x += K (z - H x) with the gain already in _k."""
        x = self._xf
        kn.correct_state(x, self._k, position_m - x.item(PP),
                         velocity_m_s - x.item(self._iv))

    def progress_speed(self) -> float:
        """How fast the encoder's position has actually moved over the last ~10 ms (m/s):
        slow and coarse, but a frozen status cannot fake it. Zero after a restart until
        half the span is known."""
        if len(self._positions) < 2:
            return 0.0
        (t0, x0), (t1, x1) = self._positions[0], self._positions[-1]
        return (x1 - x0) / (t1 - t0) if t1 - t0 >= PROGRESS_SPAN_S / 2 else 0.0


__all__ = ["HISTORY", "PROGRESS_SPAN_S", "PROGRESS_TICKS", "FilterCore"]
