"""Kalman filter for contact force and probe position (filterpy).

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
between arm and end-effector. The velocity mode is stiff (c/M is about 1200 1/s),
so the transition matrix is the exact matrix exponential for the current dt, cached.

Timing: a status read at tick k was sent right after the command of tick k-1, so
it describes the state at t_{k-1}. The filter therefore runs one period behind:
:meth:`advance` takes it from t_{k-2} to t_{k-1} with the current in force then,
:meth:`update_encoder` corrects it, and :meth:`estimate` projects one period ahead
with the current in force now. The controller acts on the projection.

FT300 samples arrive late (about 10 ms) and asynchronously. Each is compared
with the filter's prediction of the sensor at the time the sample was taken,
from a short history, and the innovation is applied now. This is the standard
lagged-innovation approximation.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.linalg import expm

from .model import NominalModel
from .motion import MotionTracker

P, V, E, VP, FC, FR, I, VF = range(8)  # noqa: E741 (I is the current state)
N_STATES = 8
DT_QUANTUM_S = 5e-5
PROGRESS_SPAN_S = 0.010  # the encoder progress that confirms fast sliding (and headroom)
PROGRESS_TICKS = 11  # 10 ms at 1 kHz; at slower rates the span is longer: only slower to agree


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


@dataclass(frozen=True, slots=True)
class Estimate:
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
    def __init__(self, model: NominalModel, *, belt_stiffness_n_per_m: float = 2013.8,
                 belt_damping_n_s_per_m: float = 2.0, rail_viscous_n_s_per_m: float = 2.0,
                 current_tau_s: float = 2e-4, speed_filter_tau_s: float = 5e-4,
                 tuning: EstimatorTuning | None = None, fused: bool = True) -> None:
        self.model = model
        self.tuning = tuning or EstimatorTuning()
        self.fused = fused
        self.k_belt = belt_stiffness_n_per_m
        self.c_belt = belt_damping_n_s_per_m
        self.c_rail = rail_viscous_n_s_per_m
        self.tau_i = current_tau_s
        self.tau_f = speed_filter_tau_s
        self.kf = KalmanFilter(dim_x=N_STATES, dim_z=2, dim_u=3)
        self.kf.H = np.zeros((2, N_STATES))
        self.kf.H[0, P] = 1.0
        self.kf.H[1, VF if speed_filter_tau_s > 0 else V] = 1.0
        t = self.tuning
        self.kf.R = np.diag([t.position_noise_m ** 2, t.velocity_noise_m_s ** 2])
        self._h_ft = np.zeros((1, N_STATES))  # the sensor reads the belt side: Fb
        self._h_ft[0, E] = self.k_belt
        self._h_ft[0, V] = self.c_belt
        self._h_ft[0, VP] = -self.c_belt
        self._r_ft = np.array([[t.ft_noise_n ** 2]])
        self._cache: dict[tuple[float, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._history: deque[tuple[float, float, float]] = deque(maxlen=256)  # t, H x, H P H
        self.t = 0.0
        self.initialised = False
        self.measured_force_n = math.nan
        self.measured_force_t = -math.inf
        self.ft_rejected = 0
        self._stretch0 = 0.0
        self._fc_prev = math.nan
        self._fc_rate = 0.0
        self.motion = MotionTracker(bandwidth_hz=self.tuning.motion_bandwidth_hz,
                                    lead=self.tuning.motion_lead)
        self._gated_in_row = 0
        self._positions: deque[tuple[float, float]] = deque(maxlen=PROGRESS_TICKS)  # (t, x)

    def restart(self, t: float) -> None:
        """Forget everything; the next encoder reading initialises the filter at ``t``."""
        self.t, self.initialised = t, False
        self._history.clear()
        self._positions.clear()
        self._fc_prev, self._fc_rate = math.nan, 0.0

    def reset(self, t: float, position_m: float, velocity_m_s: float = 0.0) -> None:
        """Start at rest in equilibrium: the belt carries the probe's weight, no contact."""
        g = self.model.gravity_n
        self.kf.x = np.zeros((N_STATES, 1))
        self.kf.x[P, 0], self.kf.x[V, 0], self.kf.x[VF, 0] = position_m, velocity_m_s, velocity_m_s
        self.kf.x[E, 0] = -g / self.k_belt
        self._stretch0 = -g / self.k_belt  # the probe sits where the encoder says, at start
        self.kf.P = np.diag([1e-8, 1e-6, (1.0 / self.k_belt) ** 2, 1e-4, 1.0, 4.0, 0.01, 1e-6])
        self.t = t
        self.initialised = True
        self._history.clear()
        self._positions.clear()

    # --- model ----------------------------------------------------------------------

    def _regime(self, v: float) -> int:
        """0: sliding, 1: maybe stuck, 2: sliding fast (friction known for sure). Fast
        needs the encoder's own progress to agree: a frozen status that repeats a speed
        while its position stands still must not make the contact force jumpy. And only
        when fused: without the FT300 nothing anchors a faster-moving force, and the
        sensorless mode's dither swings the rotor's speed past the threshold anyway
        (sensorless at 10 N: 0.94 N estimator RMSE with it, 0.21 N without)."""
        a = abs(v)
        t = self.tuning
        if a < t.stick_speed_m_s:
            return 1
        if (self.fused and a > t.fast_speed_m_s
                and self.progress_speed() * math.copysign(1.0, v) > t.fast_speed_m_s / 2):
            return 2
        return 0

    def _matrices(self, dt: float, regime: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sticking = regime == 1
        # dt quantised to 50 us: a real-time loop's jittering dt must not fill the cache
        dt = max(DT_QUANTUM_S, round(dt / DT_QUANTUM_S) * DT_QUANTUM_S)
        key = (round(dt, 7), regime)
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        m, tn = self.model, self.tuning
        mm, mp = m.reflected_mass_kg, m.probe_mass_kg
        kb, cb = self.k_belt, self.c_belt
        n = N_STATES
        a = np.zeros((n, n))
        b = np.zeros((n, 3))  # inputs: I_cmd, f_gear(v), F_g - f_rail(vp)
        a[P, V] = 1.0
        a[V, V] = -(m.damping_n_s_per_m + cb) / mm
        a[V, VP] = cb / mm
        a[V, E] = -kb / mm
        a[V, FR] = -1.0 / mm
        a[V, I] = m.force_per_amp / mm
        b[V, 1] = -1.0 / mm
        a[E, V], a[E, VP] = 1.0, -1.0
        a[VP, E], a[VP, V] = kb / mp, cb / mp
        a[VP, VP] = -(cb + self.c_rail) / mp
        a[VP, FC] = -1.0 / mp
        b[VP, 2] = 1.0 / mp
        a[I, I], b[I, 0] = -1.0 / self.tau_i, 1.0 / self.tau_i
        if self.tau_f > 0:
            a[VF, V], a[VF, VF] = 1.0 / self.tau_f, -1.0 / self.tau_f
        if not sticking:
            tau = tn.residual_slide_tau_s if self.fused else tn.residual_sensorless_tau_s
            a[FR, FR] = -1.0 / tau
        aug = np.zeros((n + 3, n + 3))
        aug[:n, :n], aug[:n, n:] = a, b
        e = expm(aug * dt)
        f, bd = e[:n, :n], e[:n, n:]
        q = np.zeros((n, n))
        fc_rate = tn.contact_force_rate_fast_n if regime == 2 else tn.contact_force_rate_n
        q[FC, FC] = fc_rate ** 2 * dt
        fr = (tn.residual_stick_n if sticking else tn.residual_fast_n if regime == 2
              else tn.residual_slide_n)
        q[FR, FR] = fr ** 2 * dt
        q[I, I] = 1e-4 * dt  # the current loop is well known
        q[VP, VP] = (0.05 ** 2) * dt  # unmodelled probe-side forces (m/s per sqrt(s))
        self._cache[key] = (f, bd, q)
        return f, bd, q

    # --- the filter -----------------------------------------------------------------

    def _input(self, current_a: float, v: float, vp: float) -> np.ndarray:
        m = self.model
        return np.array([[current_a], [m.gear_friction(v)], [m.gravity_n - m.rail_friction(vp)]])

    def advance(self, current_a: float, dt: float) -> None:
        """Propagate the filter by ``dt`` with the current in force over that interval."""
        if not self.initialised or dt <= 0:
            return
        v, vp = float(self.kf.x[V, 0]), float(self.kf.x[VP, 0])
        f, bd, q = self._matrices(dt, self._regime(v))
        self.kf.predict(u=self._input(current_a, v, vp), B=bd, F=f, Q=q)
        self.t += dt
        self._record()

    def update_encoder(self, position_m: float, velocity_m_s: float, dt: float = 0.0) -> None:
        self.motion.update(velocity_m_s, dt)
        if not self.initialised:
            self.reset(self.t, position_m, velocity_m_s)
            return
        if not (math.isfinite(position_m) and math.isfinite(velocity_m_s)):
            return
        self.kf.update(np.array([[position_m], [velocity_m_s]]))
        self._positions.append((self.t, position_m))
        self._record()

    def progress_speed(self) -> float:
        """How fast the encoder's position has actually moved over the last ~10 ms (m/s):
        slow and coarse, but a frozen status cannot fake it. Zero after a restart until
        half the span is known."""
        if len(self._positions) < 2:
            return 0.0
        (t0, x0), (t1, x1) = self._positions[0], self._positions[-1]
        return (x1 - x0) / (t1 - t0) if t1 - t0 >= PROGRESS_SPAN_S / 2 else 0.0

    def update_force(self, force_n: float, t_measured: float) -> bool:
        """Fuse one FT300 sample taken at ``t_measured``. False if refused."""
        if not math.isfinite(force_n):
            self.ft_rejected += 1
            return False
        self.measured_force_n, self.measured_force_t = force_n, t_measured
        if not (self.fused and self.initialised):
            return False
        m = self.model
        vp = float(self.kf.x[VP, 0])
        z = force_n - m.gravity_n + m.rail_friction(vp)
        fb_then, var_then = self._belt_force_at(t_measured)
        y = z - fb_then
        s = var_then + self._r_ft[0, 0]
        if y * y > self.tuning.innovation_gate ** 2 * s:
            self._gated_in_row += 1
            if self._gated_in_row < self.tuning.gate_resync:
                self.ft_rejected += 1
                return False
            # consistent outliers: the filter was wrong; re-open its contact-force variance
            self.kf.P[FC, FC] = max(float(self.kf.P[FC, FC]), min(y * y, 400.0))
        self._gated_in_row = 0
        # apply the lagged innovation to the current state with the current gain
        ph = self.kf.P @ self._h_ft.T
        s_now = float((self._h_ft @ ph)[0, 0]) + self._r_ft[0, 0]
        k = ph / s_now
        self.kf.x = self.kf.x + k * y
        i_kh = np.eye(N_STATES) - k @ self._h_ft
        self.kf.P = i_kh @ self.kf.P @ i_kh.T + k @ self._r_ft @ k.T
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
        h = self._h_ft
        return float((h @ self.kf.x)[0, 0]), float((h @ self.kf.P @ h.T)[0, 0])

    def _record(self) -> None:
        self._history.append((self.t, *self._sensor_prediction()))

    # --- outputs --------------------------------------------------------------------

    def estimate(self, current_a: float, dt: float) -> Estimate:
        """The state one period ahead of the filter (now), with ``current_a`` in force."""
        x, p = self.kf.x, self.kf.P
        if self.initialised and dt > 0:
            v0, vp0 = float(x[V, 0]), float(x[VP, 0])
            f, bd, q = self._matrices(dt, self._regime(v0))
            x = f @ x + bd @ self._input(current_a, v0, vp0)
            p = f @ p @ f.T + q
        h = self._h_ft
        stretch = float(x[E, 0])
        fc, vp = float(x[FC, 0]), float(x[VP, 0])
        surface_v = self.motion.velocity
        if self.tuning.surface_model and dt > 0:
            if math.isfinite(self._fc_prev):
                raw = (fc - self._fc_prev) / dt
                self._fc_rate += (raw - self._fc_rate) * dt / (self.tuning.force_rate_filter_s + dt)
            self._fc_prev = fc
            fast = vp - self._fc_rate / self.tuning.tissue_stiffness_n_per_m
            # blend toward the fast estimate only while the force moves quickly
            w = min(1.0, abs(self._fc_rate) / self.tuning.sudden_rate_n_s)
            surface_v = self.motion.velocity + w * (fast - self.motion.velocity)
        return Estimate(
            t=self.t + dt, force_n=float(x[FC, 0]), force_var=float(p[FC, FC]),
            position_m=float(x[P, 0]) - (stretch - self._stretch0),
            position_var=float(p[P, P] + p[E, E] - 2 * p[P, E]),
            velocity_m_s=float(x[VP, 0]), belt_force_n=float((h @ x)[0, 0]),
            measured_force_n=self.measured_force_n, measured_force_t=self.measured_force_t,
            ft_rejected=self.ft_rejected, friction_residual_n=float(x[FR, 0]),
            surface_velocity_m_s=surface_v,
        )

    def healthy(self) -> bool:
        """False if the filter has diverged (non-finite or exploding covariance)."""
        return bool(np.all(np.isfinite(self.kf.x)) and np.all(np.isfinite(self.kf.P))
                    and self.kf.P[FC, FC] < 1e4)
