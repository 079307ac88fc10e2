"""The paper's arm-only baselines: a rigid tool on a position-controlled arm.

There is no end-effector here: the probe is fixed to the arm's flange below the
FT300, so the contact force is the tissue's answer to where the arm is. The arm
is a position servo: each command reaches the joints after ``delay_s`` and the
tool follows it through a critically damped second-order lag of ``bandwidth_hz``.
Two of the arm's own force loops, as the paper ran them (paper-facts.md):

- ``pid`` (baseline B, 100 Hz): PID on the FT300's force error; its output is a
  position correction in mm added to the arm's commanded position every tick.
- ``admittance`` (baseline C, 20 Hz, the scan): v = c1 (F_m - F_t) + c2 v_prev,
  clamped to +/- v_max, moving the tool out along the surface normal.

The tissue, the platform that moves it and the FT300 model are the plant's own
(:mod:`.tissue`, :mod:`.platform`, :mod:`.ft300`). The arm's robot controller
is part of the rig, not of the appliance, which is why it lives with the plant.
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass

import numpy as np

from .disturbance import Disturbance
from .faults import FaultHooks
from .ft300 import Ft300Model
from .params import PlantParams
from .platform import Platform
from .tissue import Tissue

#: the paper's arm-only PID gains (kp mm/N, ki mm/(N tick), kd mm/N) by target force
ARM_GAINS: tuple[tuple[float, float, float, float], ...] = (
    (2.5, 0.03, 5e-8, 0.001), (5.0, 0.03, 5e-8, 0.001), (10.0, 0.03, 5e-8, 0.001),
    (15.0, 0.025, 5e-8, 0.001))
ARM_SUDDEN_GAINS = (0.02, 5e-8, 0.001)
ARM_PID_RATE_HZ = 100.0
ARM_ADMITTANCE_RATE_HZ = 20.0


def arm_gains(target_n: float, *, sudden: bool = False) -> tuple[float, float, float]:
    if sudden:
        return ARM_SUDDEN_GAINS
    row = min(ARM_GAINS, key=lambda g: abs(g[0] - target_n))
    return row[1], row[2], row[3]


@dataclass(frozen=True, slots=True)
class ArmParams:
    delay_s: float = 0.100  # command to motion: servo interface + its look-ahead filter
    bandwidth_hz: float = 1.0  # the arm's Cartesian position bandwidth (critically damped)
    tool_mass_kg: float = 0.5  # rigid probe holder + probe below the FT300
    start_gap_m: float = 0.002  # the tool starts this far above the tissue
    # admittance (not published: assumptions, docs/plant-model.md)
    admittance_c1_m_s_per_n: float = 0.002
    admittance_c2: float = 0.5
    admittance_v_max_m_s: float = 0.02


@dataclass(slots=True)
class ArmRun:
    t: np.ndarray  # substep-decimated times (1 kHz)
    true_force: np.ndarray
    ft_t: np.ndarray
    ft_force: np.ndarray


class ArmRig:
    """One arm-only trial in plant time (substeps of ``params.substep_s``)."""

    def __init__(self, params: PlantParams, disturbance: Disturbance, *, target_n: float,
                 law: str = "pid", sudden: bool = False, arm: ArmParams | None = None,
                 seed: int = 1) -> None:
        if law not in ("pid", "admittance"):
            raise ValueError(f"unknown arm law {law!r}")
        self.p, self.arm = params, arm or ArmParams()
        self.disturbance = disturbance
        self.target_n, self.law = target_n, law
        self.gains = arm_gains(target_n, sudden=sudden)
        self.tissue = Tissue(params)
        self.platform = Platform(params, disturbance(0.0)) if params.platform_lead_m > 0 else None
        self.ft300 = Ft300Model(params, FaultHooks(), random.Random(seed))
        self.z = params.surface_m - self.arm.start_gap_m  # tool tip along +x (toward tissue)
        self.zdot = 0.0
        self.z_cmd = self.z
        self.contact_n = 0.0
        self._queue: deque[tuple[float, float]] = deque()  # (t_effective, z_cmd)
        self._z_in = self.z
        self._integral = 0.0
        self._last_err: float | None = None
        self._v_prev = 0.0
        self._force_seen = 0.0
        self.ft_record: list[tuple[float, float]] = []

    def _surface(self, t: float) -> tuple[float, float]:
        p, plat = self.p, self.platform
        if plat is None:
            h = 1e-4
            return (p.surface_m - self.disturbance(t),
                    -(self.disturbance(t + h) - self.disturbance(t - h)) / (2 * h))
        return p.surface_m - plat.surface_lift_m, -plat.surface_speed_m_s

    def _control(self, t: float, dt: float) -> None:
        for s in self.ft300.poll():
            self.ft_record.append((s.t_measured, s.force_n))
            if math.isfinite(s.force_n):
                self._force_seen = s.force_n
        f = self._force_seen
        if self.law == "pid":
            kp, ki, kd = self.gains
            err = self.target_n - f
            self._integral += err
            deriv = 0.0 if self._last_err is None else err - self._last_err
            self._last_err = err
            self.z_cmd += (kp * err + ki * self._integral + kd * deriv) / 1000.0
        else:
            a = self.arm
            v = a.admittance_c1_m_s_per_n * (f - self.target_n) + a.admittance_c2 * self._v_prev
            v = max(-a.admittance_v_max_m_s, min(a.admittance_v_max_m_s, v))
            self._v_prev = v
            self.z_cmd -= v * dt  # out along the normal when pressing too hard
        self._queue.append((t + self.arm.delay_s, self.z_cmd))

    def run(self, t_end: float, window: tuple[float, float]) -> ArmRun:
        p, a = self.p, self.arm
        h = p.substep_s
        rate = ARM_PID_RATE_HZ if self.law == "pid" else ARM_ADMITTANCE_RATE_HZ
        period = 1.0 / rate
        next_tick = 0.0
        wn = 2.0 * math.pi * a.bandwidth_hz
        rows: list[tuple[float, float]] = []
        decim = max(1, round(1e-3 / h))
        t, n = 0.0, 0
        while t < t_end:
            if t >= next_tick - 1e-12:
                self._control(t, period)
                next_tick += period
            while self._queue and self._queue[0][0] <= t:
                self._z_in = self._queue.popleft()[1]
            acc = wn * wn * (self._z_in - self.z) - 2.0 * wn * self.zdot
            self.zdot += h * acc
            self.z += h * self.zdot
            ref = self.disturbance(t)
            if self.platform is not None:
                self.platform.step(h, ref, self.contact_n)
            surface, sdot = self._surface(t)
            self.contact_n = self.tissue.step(h, self.z - surface, self.zdot - sdot)
            t += h
            n += 1
            self.ft300.observe(h, self.contact_n + a.tool_mass_kg * acc)
            if self.ft300.sample_due(t):
                self.ft300.take(t, self.contact_n, a.tool_mass_kg * acc)
            self.ft300.release(t)
            if n % decim == 0 and window[0] <= t < window[1]:
                rows.append((t, self.contact_n))
        arr = np.array(rows) if rows else np.zeros((0, 2))
        fta = np.array(self.ft_record) if self.ft_record else np.zeros((0, 2))
        sel = (fta[:, 0] >= window[0]) & (fta[:, 0] < window[1])
        return ArmRun(arr[:, 0], arr[:, 1], fta[sel, 0], fta[sel, 1])
