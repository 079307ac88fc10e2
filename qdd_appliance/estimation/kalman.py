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

FT300 samples arrive late (about 10 ms) and asynchronously: lagged.py fuses them with
the lagged innovation.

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
from math import tanh

from . import kernels as kn
from .discrete import (
    DT_QUANTUM_S,
    FC,
    N_STATES,
    PROJECTED,
    VP,
    E,
    EstimatorTuning,
    Step,
    V,
)
from .discrete import P as PP
from .estimate import Estimate
from .filtercore import HISTORY, PROGRESS_SPAN_S, PROGRESS_TICKS
from .lagged import LaggedFilter

_new = tuple.__new__
DIVERGED_VAR_N2 = 1e4  # a contact-force variance above this: the filter has diverged


class ForceEstimator(LaggedFilter):
    """The filter (see the module): its state, covariance and linear algebra in
    filtercore.py, the FT300's lagged innovation in lagged.py, the timing, the split
    phase and the outputs here. :attr:`x` (8x1) and :attr:`P` (8x8) are updated in
    place; read them, never rebind them."""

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
        if self._pending_x or self._pending_p:
            kn.apply_pending(self._xf, self.P, self._k, self._ph, self._y0, self._y1,
                             self._pending_x, self._pending_p)
            self._pending_x = self._pending_p = False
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
        kn.propagate_gain(st.f, self.P, st.q, self._pp, self._tp, self._iv, self._r_pos,
                          self._r_vel, self._ph, self._k)
        self._ahead = regime
        self._next_a = self._proj_a = math.nan
        if math.isfinite(next_interval_a) and math.isfinite(projection_a):
            self._prepare(st, period, next_interval_a, projection_a, v, vp)

    def _prepare(self, st: Step, period: float, next_interval_a: float, projection_a: float,
                 v: float, vp: float) -> None:
        """The next tick's state prediction, and its projection as b6 + m6 y in the
        encoder's innovation y (linear: the corrected state is the prediction plus K y)."""
        self._set_input(next_interval_a, v, vp)
        xn = self._xnext
        kn.matvec(st.g, self._zf, xn)
        self._next_a = next_interval_a
        v_p, vp_p = xn.item(V), xn.item(VP)
        regime_p = self._regime(v_p)  # the positions are those the next tick will see
        sp = self.discrete.step(period, regime_p)
        m, out = self.model, self._proj_out
        # b6, m6 (row by row), the encoder's predicted readings, the variances, the
        # posterior speeds' priors and gains (v, vp = prior + K y, for the inputs' part)
        # and the friction inputs, as estimate() unpacks them (kernels.project)
        self._ok = kn.project(sp.g6, sp.g6x, xn, projection_a, m.gear_friction(v_p),
                              self._gravity_n - m.rail_friction(vp_p), self._k, self._pp,
                              self._iv, sp.q_fc, DIVERGED_VAR_N2, out)
        self._proj = (*out.tolist(), regime_p)
        self._cols = sp.g6u  # the projection's response to the friction inputs (linear)
        self._proj_a = projection_a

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
            self._xf[:] = self._xnext
            self.P, self._pp = self._pp, self.P
            self._prepped = self._fast = True
        else:
            x = self._xf
            v, vp = x.item(V), x.item(VP)
            self._set_input(current_a, v, vp)
            regime = self._regime(v)
            s = self._step(dt, regime)
            if (self._ahead == regime and key is not None
                    and abs(steps - key) * 4 <= key):
                kn.matvec(s.g, self._zf, self._txf)  # the state only: _pp is the covariance
                self.x[:] = self._tx
                self.P, self._pp = self._pp, self.P
                self._prepped = True
            else:
                self._predict(s)
        self._ahead = None
        self._next_a = math.nan
        self.t += dt

    def _step(self, dt: float, regime: int) -> Step:
        """The step :meth:`advance` predicts with, the input already set (the twin's
        overrides it: friction that stops the motor, estimation/twin.py)."""
        return self.discrete.step(dt, regime)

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
        return kn.row_dot(s.g, FC, self._zf)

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
            kn.matvec(s.g6, self._zf, self._x6)
            pos, stretch, fc, v, vp, fr = self._x6.tolist()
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
        return _new(Estimate, (  # (the tuple built directly: the constructor costs twice)
            self.t + dt, fc, force_var, pos - (stretch - self._stretch0), pos_var,
            vp, kb * stretch + self.c_belt * (v - vp), self.measured_force_n,
            self.measured_force_t, self.ft_rejected, fr, surface_v,
        ))

    def corrupt(self) -> None:
        """Fault injection, for the fault matrix's ``estimator-divergence`` row only: the
        covariance and its prepared prediction become non-finite, as an unstable update
        would leave them (no input can: non-finite samples are refused, outliers gated)."""
        self.P[:] = math.nan
        self._pp[:] = math.nan
        self._ok = False

    def healthy(self) -> bool:
        """False if the filter has diverged (non-finite or exploding covariance): a sum
        is finite only if every term is, and a non-finite covariance reaches the diagonal
        within one step (f is dense). On a prepared tick of the split phase: what
        finish() found of the prediction, and this tick's estimate."""
        if self._fast:
            return self._ok and math.isfinite(self._last_fc + self._y0 + self._y1)
        return (math.isfinite(sum(self._xf.tolist()) + sum(self.P.diagonal().tolist()))
                and self.P.item(FC, FC) < DIVERGED_VAR_N2)

__all__ = ["DT_QUANTUM_S", "HISTORY", "N_STATES", "PROGRESS_SPAN_S", "PROGRESS_TICKS",
           "Estimate", "EstimatorTuning", "ForceEstimator"]
