"""Kalman filter for contact force and probe position, sized for the control path.

The state follows the paper's four-state model (motor, belt, probe), with the
contact force as a random walk, plus what a real AK motor adds. Everything is
referred to the belt at the motor side, in metres of belt, newtons and amps:

    s = [p, v, e, vp, Fc, Fr, i, vf]

- p, v: belt position and speed at the motor (the encoder)
- e: belt stretch; vp: probe speed
- Fc: contact force
- Fr: the friction model's residual
- i: the actual q-current (the firmware's current loop lags the command)
- vf: the speed as the firmware reports it (after its speed filter)

    M dv/dt   = Kf i - c v - f_gear(v) - Fb - Fr,   Fb = k_b e + c_b (v - vp)
    m dvp/dt  = Fb - Fc + F_g - f_rail(vp)
    de/dt     = v - vp
    tau_i di/dt = I_cmd - i,   tau_f dvf/dt = v - vf

Modelling the probe keeps the belt mode (13 Hz: the probe ringing on the belt)
out of the contact-force estimate. Fr is a Gauss-Markov process. While the
gearbox slides it is slow, or decays to zero when no FT300 anchors it. While the
gearbox sticks, static friction can take any value in its band, so Fr is free.
The FT300 reads Fc + m a_p = Fb + F_g - f_rail: the belt side, as the sensor sits
between arm and end-effector. The matrices are in :mod:`.discrete`.

Timing: a status read at tick k was sent right after the command of tick k-1, so
it describes the state at t_{k-1}. The filter therefore runs one period behind:
:meth:`advance` takes it from t_{k-2} to t_{k-1} with the current in force then,
:meth:`update_encoder` corrects it, and :meth:`estimate` projects one period ahead
with the current in force now. The controller acts on the projection.

FT300 samples arrive late (about 10 ms) and asynchronously. Each is compared
with the filter's prediction of the sensor at the time the sample was taken,
from a short history, and the innovation is applied now. This is the standard
lagged-innovation approximation.

Cost: this runs every control tick on a Pi 4 core, so the filter is written out in
numpy on preallocated arrays (no filterpy: its predict and update copy and invert
on every call, at about four times the cost), the encoder's 2x2 innovation
covariance is inverted in scalars, and the estimate projects only the variances it
reports. :mod:`.reference` runs the same filter through filterpy's
``KalmanFilter``; a test holds the two to the same estimates.

Split phase (:meth:`ForceEstimator.split_phase`, the appliance's loop): the covariance does
not depend on the measurements, only on the regime and the step, so after the tick's
command is sent :meth:`ForceEstimator.finish` corrects the covariance with this tick's
encoder reading, fuses the FT300 samples the tick deferred, and already propagates the
covariance and computes the encoder's gain for the next tick (at the nominal period, in
the regime the state now gives, which is the one the next advance will use). The next
tick's critical path, from its start to its command, then only moves the state: four
small products instead of fifteen. A tick whose step is off the nominal period by more
than a quarter (a stall) propagates the covariance itself, as without the split.
"""

from __future__ import annotations

import math
from collections import deque
from math import tanh
from typing import NamedTuple

import numpy as np

from .discrete import (
    DT_QUANTUM_S,
    FAST,
    FC,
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
DIVERGED_VAR_N2 = 1e4  # a contact-force variance above this: the filter has diverged


class Estimate(NamedTuple):
    """One tick's estimate (a named tuple: built every tick, at a third of a frozen
    dataclass's cost)."""

    t: float
    force_n: float  # contact force
    force_var: float
    position_m: float  # probe position (belt position minus belt stretch)
    position_var: float
    velocity_m_s: float
    belt_force_n: float
    measured_force_n: float  # latest raw FT300 sample (nan if none yet)
    measured_force_t: float
    ft_rejected: int
    friction_residual_n: float
    surface_velocity_m_s: float  # smooth, lead-compensated (see motion.py)


class ForceEstimator:
    """The filter (see the module). :attr:`x` (8x1) and :attr:`P` (8x8) are updated in
    place; read them, never rebind them."""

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
        h = np.zeros(N_STATES)  # the FT300 reads the belt side: Fb
        h[E], h[V], h[VP] = self.k_belt, self.c_belt, -self.c_belt
        self._h = h
        self._h_col = h.reshape(-1, 1).copy()
        self._ph1 = np.zeros((N_STATES, 1))
        # [x; u] in one buffer, so one product with [f | bd] predicts the state
        self._z = np.zeros((N_STATES + 3, 1))
        self.x = self._z[:N_STATES]
        self._u = self._z[N_STATES:]
        self.P = np.eye(N_STATES)
        self._xf = self.x.reshape(-1)  # flat views, for scalar reads
        self._tx = np.zeros((N_STATES, 1))
        self._tp = np.zeros((N_STATES, N_STATES))
        self._ph = np.zeros((N_STATES, 2))
        self._enc_idx = np.array([PP, self._iv])  # the states the encoder measures
        self._k = np.zeros((N_STATES, 2))
        self._si = np.zeros((2, 2))
        self._y = np.zeros((2, 1))
        self._k1 = np.zeros((N_STATES, 1))
        self._x6 = np.zeros((len(PROJECTED), 1))
        self._pp = np.eye(N_STATES)  # split phase: the next tick's predicted covariance
        self._period_key: int | None = None  # split phase: the nominal step, quantised
        self._ahead: int | None = None  # the regime _pp and the gain were prepared for
        self._prepped = False  # this tick's covariance came from _pp, the gain is ready
        self._pending_p = False  # the state is corrected; the covariance waits for finish()
        self._deferred: list[tuple[float, float]] = []  # FT300 samples for finish()
        # split phase, the state's side (finish() prepares, the next tick only reads):
        self._xnext = np.zeros((N_STATES, 1))  # the next tick's predicted state
        self._next_a = math.nan  # the current that prediction assumed over its interval
        self._zp = np.zeros((N_STATES + 3, 1))  # [predicted x; the projection's inputs]
        self._b6 = np.zeros((len(PROJECTED), 1))  # the projection of the prediction
        self._m6 = np.zeros((len(PROJECTED), 2))  # the projection's response to y
        self._proj: tuple[float, ...] = ()  # b6, m6, the variances ... as floats (_prepare)
        self._cols: tuple[float, ...] = ()  # the projection's response to the friction inputs
        self._proj_a = math.nan  # the current the prepared projection assumed
        self._fast = False  # this tick runs on what finish() prepared
        self._y0 = self._y1 = 0.0  # this tick's encoder innovation (position, speed)
        self._pending_x = False  # the state's correction waits for finish()
        self._ok = True  # the prepared state and covariance are finite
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

    # --- model ----------------------------------------------------------------------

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

    # --- the filter's linear algebra (the reference overrides these three) -------------

    def _predict(self, s: Step) -> None:
        """x = f x + bd u; P = f P f^T + q (u already set)."""
        s.g.dot(self._z, out=self._tx)
        self.x[:] = self._tx
        s.f.dot(self.P, out=self._tp)
        self._tp.dot(s.ft, out=self.P)
        self.P += s.q

    def _correct_encoder(self, position_m: float, velocity_m_s: float) -> None:
        """The Kalman update with the encoder's position and speed (a 2x2 innovation,
        inverted in scalars); P symmetric by construction, K P H^T being so."""
        self._encoder_gain(self.P)
        self._correct_state(position_m, velocity_m_s)
        self._k.dot(self._ph.T, out=self._tp)
        self.P -= self._tp

    def _correct_ft(self, y: float) -> None:
        """A scalar update with an FT300 innovation ``y`` (the lagged one): k = P h / s,
        x += k y, P -= k (P h)^T (the optimal gain's form, symmetric by construction)."""
        ph = self._ph1
        self.P.dot(self._h_col, out=ph)
        s_now = float(np.dot(self._h, ph[:, 0])) + self._r_ft
        k = self._k1
        np.multiply(ph, 1.0 / s_now, out=k)
        np.multiply(k, y, out=self._tx)
        self.x += self._tx
        k.dot(ph.T, out=self._tp)
        self.P -= self._tp

    def _encoder_gain(self, p: np.ndarray) -> None:
        """The encoder's gain K (into _k) and P H^T (into _ph) for covariance ``p``."""
        iv = self._iv
        pp, pv, vv = p.item(PP, PP), p.item(PP, iv), p.item(iv, iv)
        s00, s11 = pp + self._r_pos, vv + self._r_vel
        det = s00 * s11 - pv * pv
        si = self._si
        si[0, 0], si[0, 1], si[1, 0], si[1, 1] = s11 / det, -pv / det, -pv / det, s00 / det
        p.take(self._enc_idx, axis=1, out=self._ph)
        self._ph.dot(si, out=self._k)

    def _correct_state(self, position_m: float, velocity_m_s: float) -> None:
        """x += K (z - H x) with the gain already in _k."""
        x, y = self._xf, self._y
        y[0, 0] = position_m - x.item(PP)
        y[1, 0] = velocity_m_s - x.item(self._iv)
        self._k.dot(y, out=self._tx)
        self.x += self._tx

    # --- split phase ------------------------------------------------------------------

    def split_phase(self, period_s: float) -> None:
        """Use the split phase (module doc) for a loop of ``period_s``."""
        self._period_key = round(period_s / DT_QUANTUM_S)
        self._ahead = None

    def finish(self, next_interval_a: float = math.nan,
               projection_a: float = math.nan) -> None:
        """After the tick's command (split phase only): the correction this tick's
        encoder reading left waiting (state and covariance), the deferred FT300 samples,
        and the next tick's prediction. ``next_interval_a`` is the current in force over
        the interval the next reading will describe (the one commanded a tick ago), and
        ``projection_a`` the one just commanded. Given both, the next tick's state
        prediction and its projection are prepared too, so that tick only applies its
        innovation (:meth:`estimate`); without them, only the covariance and gain."""
        if self._period_key is None or not self.initialised:
            return
        if self._pending_x:
            self._pending_x = False
            y = self._y
            y[0, 0], y[1, 0] = self._y0, self._y1
            self._k.dot(y, out=self._tx)
            self.x += self._tx
        if self._pending_p:
            self._pending_p = False
            self._k.dot(self._ph.T, out=self._tp)
            self.P -= self._tp
        self._fast = False
        self._record()  # this instant's sensor prediction, with the corrected belief
        while self._deferred:
            force_n, t_measured = self._deferred.pop(0)
            self._fuse_force(force_n, t_measured)
        xf = self._xf
        v, vp = xf.item(V), xf.item(VP)
        regime = self._regime(v)
        period = self._period_key * DT_QUANTUM_S
        st = self.discrete.step(period, regime)
        st.f.dot(self.P, out=self._tp)
        self._tp.dot(st.ft, out=self._pp)
        self._pp += st.q
        self._encoder_gain(self._pp)
        self._ahead = regime
        self._next_a = self._proj_a = math.nan
        if math.isfinite(next_interval_a) and math.isfinite(projection_a):
            self._prepare(st, period, next_interval_a, projection_a, v, vp)

    def _prepare(self, st: Step, period: float, next_interval_a: float, projection_a: float,
                 v: float, vp: float) -> None:
        """The next tick's state prediction, and its projection as b6 + m6 y in the
        encoder's innovation y (linear: the corrected state is the prediction plus K y)."""
        self._set_input(next_interval_a, v, vp)
        st.g.dot(self._z, out=self._xnext)
        self._next_a = next_interval_a
        zp = self._zp
        zp[:N_STATES] = self._xnext
        xn = self._xnext.reshape(-1)
        v_p, vp_p = xn.item(V), xn.item(VP)
        regime_p = self._regime(v_p)  # the positions are those the next tick will see
        sp = self.discrete.step(period, regime_p)
        m = self.model
        zp[N_STATES, 0] = projection_a
        zp[N_STATES + 1, 0] = m.gear_friction(v_p)
        zp[N_STATES + 2, 0] = self._gravity_n - m.rail_friction(vp_p)
        sp.g6.dot(zp, out=self._b6)
        sp.g6x.dot(self._k, out=self._m6)
        pp, k = self._pp, self._k
        q_fc = sp.q_fc
        pos_var = pp.item(PP, PP) + pp.item(E, E) - 2.0 * pp.item(PP, E)
        self._proj = (*self._b6.reshape(-1).tolist(), *self._m6.reshape(-1).tolist(),
                      xn.item(PP), xn.item(self._iv), pos_var, pp.item(FC, FC) + q_fc,
                      # the posterior speeds (v, vp = prior + K y), for the inputs' part
                      v_p, k.item(V, 0), k.item(V, 1), vp_p, k.item(VP, 0), k.item(VP, 1),
                      zp.item(N_STATES + 1), zp.item(N_STATES + 2), regime_p)
        self._cols = sp.g6u  # the projection's response to the friction inputs (linear)
        self._proj_a = projection_a
        self._ok = (math.isfinite(sum(self._proj) + sum(pp.diagonal().tolist()))
                    and pp.item(FC, FC) < DIVERGED_VAR_N2)

    # --- the filter -----------------------------------------------------------------

    def advance(self, current_a: float, dt: float) -> None:
        """Propagate the filter by ``dt`` with the current in force over that interval."""
        self._prepped = self._fast = False
        self._y0 = self._y1 = 0.0
        if not self.initialised or dt <= 0:
            self._ahead = None
            return
        key = self._period_key
        steps = round(dt / DT_QUANTUM_S)
        if steps == key and current_a == self._next_a and self._ahead is not None:
            # split phase, as prepared: the prediction is ready, the covariance too
            self.x[:] = self._xnext
            self.P, self._pp = self._pp, self.P
            self._prepped = self._fast = True
        else:
            x = self._xf
            v, vp = x.item(V), x.item(VP)
            self._set_input(current_a, v, vp)
            regime = self._regime(v)
            s = self.discrete.step(dt, regime)
            if (self._ahead == regime and key is not None
                    and abs(steps - key) * 4 <= key):
                s.g.dot(self._z, out=self._tx)  # the state only: _pp is the covariance
                self.x[:] = self._tx
                self.P, self._pp = self._pp, self.P
                self._prepped = True
            else:
                self._predict(s)
        self._ahead = None
        self._next_a = math.nan
        self.t += dt

    def update_encoder(self, position_m: float, velocity_m_s: float, dt: float = 0.0) -> None:
        self.motion.update(velocity_m_s, dt)
        if not self.initialised:
            self.reset(self.t, position_m, velocity_m_s)
            return
        if not (math.isfinite(position_m) and math.isfinite(velocity_m_s)):
            return
        if self._fast:  # split phase, prepared: the innovation only; finish() applies it
            pr = self._proj
            self._y0 = position_m - pr[18]
            self._y1 = velocity_m_s - pr[19]
            self._pending_x = self._pending_p = True
            self._prepped = False
        elif self._prepped:  # split phase: the gain is ready; finish() corrects P
            self._correct_state(position_m, velocity_m_s)
            self._prepped, self._pending_p = False, True
        else:
            self._correct_encoder(position_m, velocity_m_s)
            if self._period_key is None:
                self._record()
        self._positions.append((self.t, position_m))

    def correct_encoder(self, position_m: float, velocity_m_s: float) -> None:
        """The encoder correction alone (no surface tracker, no progress record): the
        sensorless twin's half step."""
        if self.initialised and math.isfinite(position_m) and math.isfinite(velocity_m_s):
            self._correct_encoder(position_m, velocity_m_s)
            self._record()

    def force_ahead(self, current_a: float, dt: float) -> float:
        """The contact force ``dt`` ahead with ``current_a`` in force (the estimate's
        ``force_n``, without the rest of it)."""
        xf = self._xf
        if not (self.initialised and dt > 0):
            return xf.item(FC) if self.initialised else math.nan
        s = self.discrete.step(dt, self._regime(xf.item(V)))
        self._set_input(current_a, xf.item(V), xf.item(VP))
        return float(np.dot(s.g[FC], self._z[:, 0]))

    def progress_speed(self) -> float:
        """How fast the encoder's position has actually moved over the last ~10 ms (m/s):
        slow and coarse, but a frozen status cannot fake it. Zero after a restart until
        half the span is known."""
        if len(self._positions) < 2:
            return 0.0
        (t0, x0), (t1, x1) = self._positions[0], self._positions[-1]
        return (x1 - x0) / (t1 - t0) if t1 - t0 >= PROGRESS_SPAN_S / 2 else 0.0

    def update_force(self, force_n: float, t_measured: float) -> bool:
        """Fuse one FT300 sample taken at ``t_measured`` (in the split phase: the latest
        sample is known at once, and fused by :meth:`finish`). False if refused."""
        if not math.isfinite(force_n):
            self.ft_rejected += 1
            return False
        self.measured_force_n, self.measured_force_t = force_n, t_measured
        if not (self._fused and self.initialised):
            return False
        if self._period_key is not None:
            self._deferred.append((force_n, t_measured))
            return True
        return self._fuse_force(force_n, t_measured)

    def _fuse_force(self, force_n: float, t_measured: float) -> bool:
        """The FT300 sample's lagged innovation, gated (see the module)."""
        m = self.model
        z = force_n - m.gravity_n + m.rail_friction(self._xf.item(VP))
        fb_then, var_then = self._belt_force_at(t_measured)
        y = z - fb_then
        s = var_then + self._r_ft
        if y * y > self.tuning.innovation_gate ** 2 * s:
            self._gated_in_row += 1
            if self._gated_in_row < self.tuning.gate_resync:
                self.ft_rejected += 1
                return False
            # consistent outliers: the filter was wrong; re-open its contact-force variance
            self.P[FC, FC] = max(float(self.P[FC, FC]), min(y * y, 400.0))
        self._gated_in_row = 0
        self._correct_ft(y)
        self._record()
        return True

    def _belt_force_at(self, t: float) -> tuple[float, float]:
        for ts, fb, var in reversed(self._history):
            if ts <= t + 1e-9:
                return fb, var
        if self._history:
            _, fb, var = self._history[0]
            return fb, var
        return self._sensor_prediction()

    def _sensor_prediction(self) -> tuple[float, float]:
        """The FT300's belt-side force h x and its variance h P h^T, in scalars (h has
        three terms: k_b on the stretch, c_b on the motor and -c_b on the probe speed)."""
        x, p, kb, cb = self._xf, self.P, self.k_belt, self.c_belt
        fb = kb * x.item(E) + cb * (x.item(V) - x.item(VP))
        dv = p.item(V, V) + p.item(VP, VP) - 2.0 * p.item(V, VP)
        var = (kb * kb * p.item(E, E) + cb * cb * dv
               + 2.0 * kb * cb * (p.item(E, V) - p.item(E, VP)))
        return fb, var

    def _record(self) -> None:
        """The sensor prediction now, for the FT300's lagged innovation: once per instant
        (after the encoder's correction, or at the estimate if none came), and only when
        fused (nothing else reads it)."""
        if not self._fused:
            return
        entry = (self.t, *self._sensor_prediction())
        hist = self._history
        if hist and hist[-1][0] == self.t:
            hist[-1] = entry  # the same instant, corrected: the newer belief replaces it
        else:
            hist.append(entry)

    # --- outputs --------------------------------------------------------------------

    def estimate(self, current_a: float, dt: float) -> Estimate:
        """The state one period ahead of the filter (now), with ``current_a`` in force.
        In the split phase, on a tick as prepared, the projection is the prepared one plus
        the innovation's part and the friction inputs' change at the corrected speeds: the
        projection is linear in both, so this is the full projection, in scalars."""
        if self._fast and current_a == self._proj_a and round(dt / DT_QUANTUM_S) == \
                self._period_key:
            y0, y1 = self._y0, self._y1
            (b0, b1, b2, b3, b4, b5, m00, m01, m10, m11, m20, m21, m30, m31, m40, m41, m50,
             m51, _, _, pos_var, force_var, v_p, kv0, kv1, vp_p, kp0, kp1, u1, u2,
             regime_p) = self._proj
            v_post = v_p + kv0 * y0 + kv1 * y1
            if self._regime(v_post) == regime_p:  # at the corrected speed: as prepared
                m = self.model  # its gear_friction and rail_friction, inlined
                vp_post = vp_p + kp0 * y0 + kp1 * y1
                d1 = m.gear_coulomb_n * tanh(v_post / m.friction_velocity_m_s) - u1
                d2 = (self._gravity_n - m.rail_coulomb_n * tanh(vp_post / m.friction_velocity_m_s)
                      - u2)
                c10, c11, c12, c13, c14, c15, c20, c21, c22, c23, c24, c25 = self._cols
                fc = b2 + m20 * y0 + m21 * y1 + c12 * d1 + c22 * d2
                self._last_fc = fc
                return self._estimate(
                    dt, b0 + m00 * y0 + m01 * y1 + c10 * d1 + c20 * d2,
                    b1 + m10 * y0 + m11 * y1 + c11 * d1 + c21 * d2, fc,
                    b3 + m30 * y0 + m31 * y1 + c13 * d1 + c23 * d2,
                    b4 + m40 * y0 + m41 * y1 + c14 * d1 + c24 * d2,
                    b5 + m50 * y0 + m51 * y1 + c15 * d1 + c25 * d2, pos_var, force_var)
        if self._pending_x:  # prepared, but this tick is not as prepared: correct now
            self._pending_x = False
            self._correct_state(self._y0 + self._xf.item(PP), self._y1 + self._xf.item(self._iv))
        hist = self._history
        if (self._period_key is None and self.initialised
                and (not hist or hist[-1][0] != self.t)):
            self._record()  # no encoder reading this tick: the prediction stands
        xf = self._xf
        if self.initialised and dt > 0:
            v_c = xf.item(V)
            s = self.discrete.step(dt, self._regime(v_c))
            self._set_input(current_a, v_c, xf.item(VP))
            s.g6.dot(self._z, out=self._x6)
            pos, stretch, fc, v, vp, fr = self._x6.reshape(-1).tolist()
            q_fc = s.q.item(FC, FC)
        else:
            pos, stretch, fc, v, vp, fr = (xf.item(i) for i in PROJECTED)
            q_fc = 0.0
        # the variances for telemetry: the filter's, one period behind, with the force's
        # random walk over the period (projecting P through f costs more than it tells)
        p = self.P
        pos_var = p.item(PP, PP) + p.item(E, E) - 2.0 * p.item(PP, E)
        force_var = p.item(FC, FC) + q_fc
        self._last_fc = fc
        return self._estimate(dt, pos, stretch, fc, v, vp, fr, pos_var, force_var)

    def _estimate(self, dt: float, pos: float, stretch: float, fc: float, v: float,
                  vp: float, fr: float, pos_var: float, force_var: float) -> Estimate:
        surface_v = self.motion.velocity
        t = self.tuning
        if t.surface_model and dt > 0:
            if math.isfinite(self._fc_prev):
                raw = (fc - self._fc_prev) / dt
                self._fc_rate += (raw - self._fc_rate) * dt / (t.force_rate_filter_s + dt)
            self._fc_prev = fc
            fast = vp - self._fc_rate / t.tissue_stiffness_n_per_m
            # blend toward the fast estimate only while the force moves quickly
            w = min(1.0, abs(self._fc_rate) / t.sudden_rate_n_s)
            surface_v = surface_v + w * (fast - surface_v)
        kb = self.k_belt
        return Estimate(
            self.t + dt, fc, force_var, pos - (stretch - self._stretch0), pos_var,
            vp, kb * stretch + self.c_belt * (v - vp), self.measured_force_n,
            self.measured_force_t, self.ft_rejected, fr, surface_v,
        )

    def healthy(self) -> bool:
        """False if the filter has diverged (non-finite or exploding covariance): a sum
        is finite only if every term is, and a non-finite covariance reaches the diagonal
        within one step (f is dense). On a prepared tick of the split phase: what
        finish() found of the prediction, and this tick's estimate."""
        if self._fast:
            return self._ok and math.isfinite(self._last_fc + self._y0 + self._y1)
        return (math.isfinite(sum(self._xf.tolist()) + sum(self.P.diagonal().tolist()))
                and self.P.item(FC, FC) < DIVERGED_VAR_N2)


__all__ = ["DT_QUANTUM_S", "N_STATES", "Estimate", "EstimatorTuning", "ForceEstimator"]
