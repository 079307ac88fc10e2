"""The end-effector's mechanics: the paper's four-state model plus what the real device has.

States: motor shaft angle and rate (theta, omega), probe position and velocity
(x, v), the belt slip offset, winding and board temperatures, and the actual
q-axis current (first-order current loop). Fixed substeps of ``substep_s``;
velocities are updated first (friction applied implicitly as an impulse that can
stop but never reverse a body, so stiction holds exactly), positions after
(semi-implicit Euler). docs/plant-model.md gives the stability argument.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

from . import fastloop
from .disturbance import Disturbance, NoMotion
from .fastloop import DERATE_C, TRIP_C, FilterSink, Firmware
from .params import PlantParams
from .platform import Platform
from .tissue import Tissue

__all__ = ["DERATE_C", "TRIP_C", "Physics", "PlantState"]


@dataclass(slots=True)
class PlantState:
    t: float = 0.0
    theta: float = 0.0  # motor shaft angle (rad)
    omega: float = 0.0  # motor shaft rate (rad/s)
    x: float = 0.0  # probe position along the rail (m), 0 = retracted
    v: float = 0.0
    slip_m: float = 0.0  # accumulated belt slip (m)
    current_a: float = 0.0  # actual q-axis current
    winding_c: float = 25.0
    board_c: float = 25.0
    contact_n: float = 0.0  # tissue reaction on the probe (>= 0)
    belt_n: float = 0.0
    endstop_n: float = 0.0
    accel: float = 0.0  # probe acceleration, for the force sensor's inertial term
    surface_m: float = 0.0  # where the tissue surface is now
    platform_error_m: float = 0.0  # the platform's reference minus its lift
    body_m: float = 0.0  # the end-effector body's deflection on the PLA frame (+x)
    body_v: float = 0.0
    body_accel: float = 0.0
    sensor_n: float = 0.0  # what the FT300 flange carries (gravity tared), before its filter

    @property
    def output_angle(self) -> float:
        return self.theta


class Physics:
    """Integrates the end-effector. ``current_ref(state)`` is evaluated every substep."""

    def __init__(self, params: PlantParams, disturbance: Disturbance | None = None) -> None:
        self.p = params
        self.disturbance: Disturbance = disturbance or NoMotion()
        #: an external force on the probe (bench fixtures: a force gauge, a hammer), N
        self.external: Callable[[PlantState], float] | None = None
        #: the arm's offset of the end-effector's base along the probe axis (m, + toward
        #: the tissue) and its speed: added to the probe tip where it meets the tissue
        #: (centringarm.py; held over each run of the fast loop)
        self.base_offset_m = 0.0
        self.base_speed_m_s = 0.0
        #: the fast loop's pieces, built at its first run (``fastloop.parts_of``)
        self.fast_parts: fastloop.Parts | None = None
        if "numba" in sys.modules:  # the compiled fast loop, where numba is loaded anyway
            from . import fastkernel  # noqa: F401 (here, never in a run: plant-model.md)
        n, r = params.gear_ratio, params.pulley_radius_m
        x0 = params.start_position_m
        self._precompute()
        d0 = self.disturbance(0.0)
        self.tissue = Tissue(params)
        #: the tissue platform (None: an ideal position source, ``platform_lead_m`` = 0)
        self.platform = Platform(params, d0) if params.platform_lead_m > 0.0 else None
        # start at rest in static equilibrium: the belt already carries the probe's weight
        self.state = PlantState(theta=x0 * n / r, x=x0, winding_c=params.ambient_c,
                                board_c=params.ambient_c, surface_m=params.surface_m - d0,
                                slip_m=params.gravity_n / self._k1, belt_n=-params.gravity_n,
                                body_m=params.gravity_n / self._kf if self._kf else 0.0)

    def _precompute(self) -> None:
        p = self.p
        n, r = p.gear_ratio, p.pulley_radius_m
        self._k = r / n  # m of belt per rad of motor shaft
        self._tau_c_gear = p.gearbox_coulomb_n * self._k  # motor-side Coulomb torque
        self._b_gear = p.motor_damping_nm_s_per_rad
        self._alpha = 1.0 - math.exp(-p.substep_s / p.current_time_constant_s)
        self._fg = p.gravity_n
        # the belt drive: both spans in parallel (k_b, the paper's figure) until the slack
        # span unloads at twice the tensioner's preload; then one span (k_b / 2) carries
        # it, up to the tooth-jump (slip) force
        self._k1 = p.belt_stiffness_n_per_m
        self._k2 = p.belt_stiffness_n_per_m / 2.0
        # the body (motor, pulley, rails) on the PLA frame below the FT300: 0 = rigid
        self._kf = p.frame_stiffness_n_per_m
        self._cf = 2.0 * p.frame_damping_ratio * math.sqrt(self._kf * p.body_mass_kg)
        self._knee_n = min(2.0 * p.tensioner_preload_n, p.belt_slip_force_n)
        self._knee_m = self._knee_n / self._k1
        self._slip_m = self._knee_m + (p.belt_slip_force_n - self._knee_n) / self._k2
        self._pitch = p.belt_tooth_pitch_m
        # the motor's electromagnetic torque constant: the paper's K_t is a calibrated
        # force per amp at the pulley under load, so it already has the gear's load loss in it
        self._kt_em = p.torque_constant_nm_per_a * (1.0 + p.gear_load_friction)
        self._mu_load = p.gear_load_friction * self._k  # motor-side friction per N of belt
        self._cog = p.cogging_torque_nm
        self._cog_n = p.cogging_periods_per_rev  # per motor-shaft revolution (theta)
        self._rip = p.torque_ripple_fraction
        self._rip_n = p.ripple_periods_per_rev
        h = p.substep_s
        # the fast loop's constants (fastloop.py), each computed as the reference substep
        # computes it, so the two agree bit for bit
        self.consts = (
            self._k, self._alpha, self._knee_m, self._k1, p.belt_damping_n_s_per_m, self._fg,
            p.travel_m, p.rail_viscous_n_s_per_m, h / p.probe_mass_kg, p.probe_mass_kg,
            p.rail_coulomb_n, p.rail_load_friction, p.stribeck_velocity_m_s, p.stiction_ratio - 1.0,
            self._kf,
            self._cf, p.body_mass_kg, p.phase_resistance_ohm, p.ambient_c,
            p.winding_thermal_resistance_k_per_w, p.winding_thermal_capacity_j_per_k,
            p.board_loss_ohm, p.board_thermal_resistance_k_per_w,
            p.board_thermal_capacity_j_per_k)
        self.motor_consts = (
            self._k, self._kt_em, self._rip, self._rip_n, self._b_gear, self._cog, self._cog_n,
            p.rotor_inertia_kg_m2, h / p.rotor_inertia_kg_m2, self._tau_c_gear, self._mu_load,
            p.stribeck_velocity_m_s / self._k)

    def contact_force(self, x: float, v: float, t: float) -> tuple[float, float]:
        """The tissue's reaction at probe position ``x`` and speed ``v`` now (without
        advancing its relaxation), and where its surface is."""
        surface, sdot = self.surface(t)
        return self.tissue.peek(x + self.base_offset_m - surface,
                                v + self.base_speed_m_s - sdot), surface

    def surface(self, t: float) -> tuple[float, float]:
        """Where the tissue surface is and how fast it moves along +x."""
        p = self.p
        plat = self.platform
        if plat is not None:
            return p.surface_m - plat.surface_lift_m, -plat.surface_speed_m_s
        # an ideal source: surface velocity by a small central difference
        h = 1e-4
        sdot = -(self.disturbance(t + h) - self.disturbance(t - h)) / (2 * h)
        return p.surface_m - self.disturbance(t), sdot

    @property
    def belt_stiffness_n_per_m(self) -> float:
        """The belt drive's small-load stiffness (both spans carrying: the paper's k_b)."""
        return self._k1

    def belt_force(self, stretch: float) -> float:
        """The belt drive's spring force at this stretch, below the slip force."""
        if -self._knee_m <= stretch <= self._knee_m:
            return self._k1 * stretch
        return math.copysign(self._knee_n + self._k2 * (abs(stretch) - self._knee_m), stretch)

    def tooth_jump(self, stretch: float) -> float:
        """How far the belt slips (m, signed) at a stretch beyond the slip force: whole teeth
        (``belt_tooth_pitch_m``) until the stretch is back below it; 0 pitch: just enough
        (a perfectly plastic slip that holds the slip force)."""
        over = abs(stretch) - self._slip_m
        pitch = self._pitch
        if pitch <= 0.0:
            return math.copysign(over, stretch)
        return math.copysign(math.ceil(over / pitch) * pitch, stretch)

    def beyond_knee(self, stretch: float) -> tuple[float, float]:
        """Past the tensioner's knee: the belt's spring force and how far it slips (whole
        teeth, beyond the slip force; else 0)."""
        if stretch > self._slip_m or stretch < -self._slip_m:
            jump = self.tooth_jump(stretch)
            return self.belt_force(stretch - jump), jump
        return self.belt_force(stretch), 0.0

    def endstop(self, x: float, v: float) -> float:
        """The end stops' force on the probe at ``x`` moving at ``v`` (0 between them)."""
        p = self.p
        if x < 0.0:
            return -p.endstop_stiffness_n_per_m * x - (p.endstop_damping_n_s_per_m * min(v, 0.0))
        if x > p.travel_m:
            return -p.endstop_stiffness_n_per_m * (x - p.travel_m) - (
                p.endstop_damping_n_s_per_m * max(v, 0.0))
        return 0.0

    def advance(self, duration: float, current_ref: Callable[[PlantState], float]) -> None:
        """Integrate ``duration`` seconds in whole substeps (remainder carried in time)."""
        p = self.p
        h = p.substep_s
        steps = int(duration / h + 1e-9)
        for _ in range(steps):
            self.substep(h, current_ref(self.state))

    def substep(self, h: float, i_ref: float) -> None:
        """The reference substep: one call per effect (``fastloop`` is the same, inlined)."""
        s = self.state
        s.current_a += (i_ref - s.current_a) * self._alpha  # the current loop
        f_spring, f_belt = self._belt(s)
        plat = self.platform  # the platform moves the tissue; the tissue answers the probe
        if plat is not None:
            plat.step(h, self.disturbance(s.t), s.contact_n)
            s.platform_error_m = plat.tracking_error_m
        surface, sdot = self.surface(s.t)
        f_contact = self.tissue.step(h, s.x + s.body_m + self.base_offset_m - surface,
                                     s.v + s.body_v + self.base_speed_m_s - sdot)
        s.surface_m = surface
        f_stop = self.endstop(s.x, s.v)
        omega = self._shaft_rate(h, s, f_belt, f_spring)
        self._probe_and_body(h, s, f_belt, f_contact, f_stop)
        s.omega = omega
        s.theta += h * omega
        s.x += h * s.v
        s.contact_n, s.belt_n, s.endstop_n = f_contact, f_belt, f_stop
        self._thermal(h, s, s.current_a)
        s.t += h

    def _belt(self, s: PlantState) -> tuple[float, float]:
        """The belt's spring force (tensioner knee; beyond the slip force the teeth jump)
        and its whole force with damping."""
        stretch = self._k * s.theta - s.x - s.slip_m
        stretch_rate = self._k * s.omega - s.v
        if stretch > self._slip_m or stretch < -self._slip_m:
            jump = self.tooth_jump(stretch)
            s.slip_m += jump
            f_spring = self.belt_force(stretch - jump)
        else:
            f_spring = self.belt_force(stretch)
        return f_spring, f_spring + self.p.belt_damping_n_s_per_m * stretch_rate

    def _shaft_rate(self, h: float, s: PlantState, f_belt: float, f_spring: float) -> float:
        """The motor shaft's new rate: torque with ripple, cogging, gear friction with load."""
        p, th = self.p, s.theta
        tau_em = self._kt_em * s.current_a
        if self._rip:
            tau_em *= 1.0 + self._rip * math.sin(self._rip_n * th)
        tau = tau_em - self._k * f_belt - self._b_gear * s.omega
        if self._cog:
            tau -= self._cog * math.sin(self._cog_n * th)
        omega = s.omega + h * tau / p.rotor_inertia_kg_m2
        return _friction(omega, s.omega, h / p.rotor_inertia_kg_m2,
                         self._tau_c_gear + self._mu_load * abs(f_spring),
                         p.stiction_ratio, p.stribeck_velocity_m_s / self._k)

    def _probe_and_body(self, h: float, s: PlantState, f_belt: float, f_contact: float,
                        f_stop: float) -> None:
        """The probe on the moving body (rail friction), and the body on its PLA frame:
        new velocities and accelerations, and what the FT300's flange carries."""
        p = self.p
        f = f_belt - f_contact + self._fg + f_stop - p.rail_viscous_n_s_per_m * s.v
        if self.external is not None:
            f += self.external(s)
        v_free = s.v + h * (f / p.probe_mass_kg - s.body_accel)  # on the moving body
        v = _friction(v_free, s.v, h / p.probe_mass_kg,
                      p.rail_coulomb_n + p.rail_load_friction * f_contact, p.stiction_ratio,
                      p.stribeck_velocity_m_s)
        s.accel = (v - s.v) / h
        if self._kf:
            # the body carries the reactions of everything that acts on the carriage from it
            # (belt, stops, rail drag and friction); the frame holds it to the flange
            on_carriage = (f_belt + f_stop - p.rail_viscous_n_s_per_m * s.v
                           + p.probe_mass_kg * (v - v_free) / h)
            spring = -self._kf * s.body_m - self._cf * s.body_v
            s.body_accel = (spring - on_carriage) / p.body_mass_kg
            s.body_v += h * s.body_accel
            s.body_m += h * s.body_v
            s.sensor_n = spring + self._fg
        else:
            s.sensor_n = f_contact + p.probe_mass_kg * s.accel
        s.v = v

    def _thermal(self, h: float, s: PlantState, i: float) -> None:
        """Copper loss 1.5 I^2 R (q-current amplitude), R rising with temperature; the board."""
        p = self.p
        r_w = p.phase_resistance_ohm * (1.0 + 0.00393 * (s.winding_c - 25.0))
        p_w = 1.5 * i * i * r_w
        s.winding_c += h * (p_w - (s.winding_c - p.ambient_c) / p.winding_thermal_resistance_k_per_w
                            ) / p.winding_thermal_capacity_j_per_k
        p_b = i * i * p.board_loss_ohm
        s.board_c += h * (p_b - (s.board_c - p.ambient_c) / p.board_thermal_resistance_k_per_w
                          ) / p.board_thermal_capacity_j_per_k

    def run_until(self, t_end: float, t_event: float, current_ref: Callable[[PlantState], float],
                  sensor: FilterSink | None = None, heat_c: float = 0.0,
                  firmware: Firmware | None = None) -> int:
        """The fast loop: substeps while ``t + h <= t_end`` (to 1e-12 s), stopping early after
        the substep that reaches ``t_event``. Returns how many substeps it took.

        Physically and numerically the same as calling :meth:`substep` (the reference)
        each substep, then adding ``heat_c`` to the board and feeding ``sensor``'s low-pass
        the flange force: the same operations in the same order, on locals
        (``fastloop.py``; ``tests/test_plant_physics_fastloop.py`` checks it bit for bit).
        ``current_ref`` sees an up-to-date ``t``, ``theta``, ``omega``, ``winding_c``,
        ``board_c`` and ``current_a``; the other fields of the state are written back at
        the end only. ``firmware`` (the emulator whose ``current_ref`` this is) may offer a
        held current (:meth:`~.firmware.FirmwareEmulator.held_current`): then its speed
        filter runs here, and ``current_ref`` is called only once a timeout or the thermal
        limits could matter, exactly when the firmware itself would act on them. With an
        external force (a bench fixture, which reads the whole state) it runs the
        reference substep instead.
        """
        return fastloop.run_until(self, t_end, t_event, current_ref, sensor, heat_c, firmware)


def _friction(v_new: float, v_old: float, h_over_m: float, coulomb: float,
              stiction_ratio: float, v_stribeck: float) -> float:
    """Apply Coulomb/Stribeck friction implicitly: an impulse that may bring the body to
    rest but never reverses it. At rest it holds up to the breakaway force."""
    speed = abs(v_old)
    f = coulomb * (1.0 + (stiction_ratio - 1.0) * math.exp(-(speed / v_stribeck) ** 2))
    dv = h_over_m * f
    if v_new > dv:
        return v_new - dv
    if v_new < -dv:
        return v_new + dv
    return 0.0
