"""The tissue platform as the paper built it: an AK80-9 on a lead screw under its own
position loop, carrying the tissue toward and away from the probe.

The reference is the disturbance profile (breathing, sudden, scan). The motor's
position PID is the firmware emulator's (``firmware.POS_*``, output side) on the
AK80-9 profile's torque constant, gear ratio and rotor inertia, so the platform
shares the profile a real one would be driven with. The screw turns rotation into
lift (``platform_lead_m`` per output revolution); its nut friction grows with the
axial load (efficiency ``platform_screw_efficiency``), so the contact force the probe
puts on the tissue loads the loop, and it lags more the harder the probe presses.
The stage sits on a finite mount stiffness in series with the tissue.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

from ..protocol.profiles import MotorConstants, load_profile
from .params import PlantParams
from .tissue import Tissue

PLATFORM_PROFILE = "ak80-9-servo"
GRAVITY = 9.81
MOUNT_DAMPING_RATIO = 0.1  # printed PETG surface on an aluminium stage: lightly damped


@lru_cache(maxsize=1)
def platform_motor() -> MotorConstants:
    """The AK80-9's constants, from the same profile a real platform is driven with."""
    return load_profile(PLATFORM_PROFILE).motor


class Platform:
    """The platform's lift ``y`` (m, toward the probe) following ``reference(t)``."""

    def __init__(self, params: PlantParams, reference0: float = 0.0) -> None:
        from . import firmware  # the emulator's position loop (firmware imports physics)

        self._kp, self._kd, self._ki = (firmware.POS_KP_A_PER_RAD, firmware.POS_KD_A_PER_RAD_S,
                                        firmware.POS_KI_A_PER_RAD_S)
        motor = platform_motor()
        self._m_per_rad = params.platform_lead_m / (2.0 * math.pi)
        self._kt_out = motor.output_torque_per_amp
        self._j_out = motor.rotor_inertia_kg_m2 * motor.gear_ratio ** 2
        self._limit = motor.peak_current_a
        # the supply caps the winding voltage: R i + K_e w_motor <= V (KV: rpm per volt)
        self._gear = motor.gear_ratio
        self._r = motor.phase_resistance_ohm
        self._ke = 60.0 / (2.0 * math.pi * params.platform_kv_rpm_per_v)  # V s/rad, motor
        self._supply = params.platform_supply_v
        self._drag = params.platform_drag_nm
        eff = params.platform_screw_efficiency
        self._loss = 1.0 / eff - 1.0 if eff > 0.0 else 1e9  # friction / load torque
        self._stage_n = params.platform_stage_mass_kg * GRAVITY
        self.phi = reference0 / self._m_per_rad  # output shaft angle (rad)
        self.omega = 0.0
        # start at rest holding the stage: the integrator carries the weight
        self.integral = self._stage_n * self._m_per_rad / self._kt_out / self._ki
        self.current_a = 0.0
        self.ref_prev_m = reference0
        # the stage on its mount: a mass on a spring above the screw, pushed by the probe
        self._m_stage = params.platform_stage_mass_kg
        self._k_mount = params.platform_mount_stiffness_n_per_m
        self._c_mount = 2.0 * MOUNT_DAMPING_RATIO * math.sqrt(self._k_mount * self._m_stage)
        self.sag_m = 0.0  # the mount's deflection away from the probe (m)
        self.sag_rate = 0.0

    @property
    def lift_m(self) -> float:
        return self.phi * self._m_per_rad

    @property
    def speed_m_s(self) -> float:
        return self.omega * self._m_per_rad

    @property
    def surface_lift_m(self) -> float:
        """Where the tissue's base is: the screw's lift less the mount's sag."""
        return self.phi * self._m_per_rad - self.sag_m

    @property
    def surface_speed_m_s(self) -> float:
        return self.omega * self._m_per_rad - self.sag_rate

    @property
    def tracking_error_m(self) -> float:
        """The last reference less the screw's lift."""
        return self.ref_prev_m - self.phi * self._m_per_rad

    def step(self, h: float, reference_m: float, contact_n: float) -> None:
        """Advance ``h`` seconds; ``contact_n`` is the probe's push on the tissue (down)."""
        ref = reference_m / self._m_per_rad
        ref_rate = (reference_m - self.ref_prev_m) / (h * self._m_per_rad)
        self.ref_prev_m = reference_m
        err = ref - self.phi
        self.integral += err * h
        i = self._kp * err + self._kd * (ref_rate - self.omega) + self._ki * self.integral
        i = max(-self._limit, min(self._limit, i))
        emf = self._ke * self.omega * self._gear
        if i * self.omega > 0.0:  # driving with the motion: the back-EMF leaves less headroom
            headroom = max(0.0, (self._supply - abs(emf)) / self._r)
            i = math.copysign(min(abs(i), headroom), i)
        self.current_a = i
        axial = self._stage_n + contact_n  # what the nut lifts
        load = axial * self._m_per_rad
        friction = abs(load) * self._loss + self._drag
        omega = self.omega + h * (self._kt_out * i - load) / self._j_out
        # friction as an impulse that can stop but never reverse the screw (self-locking)
        dv = h * friction / self._j_out
        if omega > dv:
            omega -= dv
        elif omega < -dv:
            omega += dv
        else:
            omega = 0.0
        self.omega = omega
        self.phi += h * omega
        # the mount (static weight carried at rest: only the contact force sags it)
        acc = (contact_n - self._k_mount * self.sag_m
               - self._c_mount * self.sag_rate) / self._m_stage
        self.sag_rate += h * acc
        self.sag_m += h * self.sag_rate

    def kernel_consts(self, h: float, surface0_m: float, tissue: Tissue) -> tuple[float, ...]:
        """The constants of the compiled contact step (``fastkernel.contact``) for a step
        of ``h``: the screw's and its loop's, the tissue's law, h, the surface at rest and
        h times the lead per radian."""
        return (self._m_per_rad, self._kp, self._kd, self._ki, self._limit, self._ke,
                self._supply, self._r, self._gear, self._stage_n, self._loss, self._drag,
                self._kt_out, self._j_out, self._k_mount, self._c_mount, self._m_stage,
                *tissue.law(h), h, surface0_m, h * self._m_per_rad)

    def stepper(self, h: float, surface0_m: float, tissue: Tissue) -> tuple[
            Callable[[float, float, float], float], Callable[[float], None], Callable[[], float]]:
        """:meth:`step` and the tissue it carries (:meth:`.tissue.Tissue.step`) for the fast
        loop (``fastparts.contact``), on a copy of their states:
        ``contact(reference, x, v)`` advances both by ``h`` (the same operations, bit for
        bit) and returns the tissue's force on a probe tip at ``x`` moving at ``v``;
        ``load(contact now)`` takes the copy, ``store()`` writes it back and returns where
        the surface is. (The compiled loop, ``fastkernel``, compiles the same step.)"""
        from .fastparts import contact as step

        pc = self.kernel_consts(h, surface0_m, tissue)
        ps = [0.0] * 11

        def contact(reference_m: float, x_m: float, v_m: float) -> float:
            return step(pc, ps, reference_m, x_m, v_m)

        def load(contact_n: float) -> None:
            ps[:10] = (self.phi, self.omega, self.integral, self.current_a, self.ref_prev_m,
                       self.sag_m, self.sag_rate, tissue.relax_n, tissue.elastic_prev_n,
                       contact_n)

        def store() -> float:
            (self.phi, self.omega, self.integral, self.current_a, self.ref_prev_m, self.sag_m,
             self.sag_rate, tissue.relax_n, tissue.elastic_prev_n, _, surface) = ps
            return surface

        return contact, load, store
