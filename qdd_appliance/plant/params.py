"""Every parameter of the virtual plant, with its default and where it comes from.

docs/plant-model.md explains each value. Units are SI unless the name says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

from ..config.tomlread import Table


@dataclass(frozen=True, slots=True)
class PlantParams:
    # --- transmission (paper) --------------------------------------------------------
    gear_ratio: float = 6.0
    pulley_radius_m: float = 0.04825
    rotor_inertia_kg_m2: float = 2.435e-5
    torque_constant_nm_per_a: float = 0.078  # true K_t of the simulated motor (motor side)
    belt_stiffness_n_per_m: float = 2013.8
    belt_damping_n_s_per_m: float = 3.0  # assumption: zeta ~ 0.1 for the belt mode
    belt_slip_force_n: float = 15.0  # paper: belt slips above about 15 N
    belt_tooth_pitch_m: float = 0.002  # GT2: a slip jumps whole 2 mm teeth; 0 = plastic slip
    tensioner_preload_n: float = 6.5  # each span's pretension: the slack span unloads at 2x
    frame_stiffness_n_per_m: float = 50000.0  # PLA frame between the FT300 flange and the body
    frame_damping_ratio: float = 0.03  # PLA loss factor ~0.06
    body_mass_kg: float = 0.83  # paper: 1.13 kg end-effector, less the probe carriage
    # --- probe carriage ---------------------------------------------------------------
    probe_mass_kg: float = 0.30  # not in the paper: assumption, calibrated later
    probe_angle_deg: float = 0.0  # probe axis from vertical; 0 = pointing down
    travel_m: float = 0.052
    endstop_stiffness_n_per_m: float = 2.0e5
    endstop_damping_n_s_per_m: float = 300.0
    start_position_m: float = 0.002
    # --- friction (backdrive 4.1 N; backdrive torque 0.2 Nm) -------------------------
    gearbox_coulomb_n: float = 2.95  # motor + planetary stage, referred to the probe
    rail_coulomb_n: float = 0.3
    #: the rail carriage's friction per N of contact force: the probe's axis sits off the
    #: rail's, so the contact force is a moment on the carriage, pressing its bearings in
    #: proportion (docs/plant-model.md: 0 = a pure axial load)
    rail_load_friction: float = 0.0
    stiction_ratio: float = 1.2  # breakaway / Coulomb
    stribeck_velocity_m_s: float = 0.002
    gear_load_friction: float = 0.02  # planetary mesh loss (98 %): friction per N transmitted
    motor_damping_nm_s_per_rad: float = 0.03  # paper's b_m = J_m / tau_mech (motor shaft)
    rail_viscous_n_s_per_m: float = 2.0
    # --- AK60-6 cogging and torque ripple (motor shaft) -----------------------------
    cogging_torque_nm: float = 0.001  # amplitude; ~0.2 % of the 0.5 Nm rated motor torque
    cogging_periods_per_rev: float = 168.0  # LCM(24 slots, 28 magnets)
    torque_ripple_fraction: float = 0.005  # of K_t * i, at 6x the electrical frequency
    ripple_periods_per_rev: float = 84.0  # 6 x 14 pole pairs
    # --- motor electrical / thermal -------------------------------------------------
    current_time_constant_s: float = 2.0e-4  # FOC current loop, ~800 Hz bandwidth
    phase_resistance_ohm: float = 0.11849
    ambient_c: float = 25.0
    winding_thermal_resistance_k_per_w: float = 10.0
    winding_thermal_capacity_j_per_k: float = 60.0
    board_thermal_resistance_k_per_w: float = 4.0
    board_thermal_capacity_j_per_k: float = 40.0
    board_loss_ohm: float = 0.03  # FET conduction + shunt, I^2 R on the driver board
    # --- tissue (Hunt-Crossley) ----------------------------------------------------
    surface_m: float = 0.020  # resting tissue surface along the rail
    tissue_stiffness: float = 5000.0  # N / m^n
    tissue_exponent: float = 1.5
    tissue_damping_s_per_m: float = 1.0  # Hunt-Crossley lambda
    # a generic elastic tissue by default; the paper's two (porcine, phantom) are presets in
    # tissue.py, chosen by [sim] tissue and by `qdd bench force --tissue`
    tissue_stiffening_per_m: float = 0.0  # > 0: Fung's exponential law instead of k d^n
    tissue_initial_stiffness_n_per_m: float = 0.0  # the exponential law's stiffness at d = 0
    tissue_relax_fraction: float = 0.0  # QLV: the share of stiffness that relaxes
    tissue_relax_time_s: float = 1.5
    # --- tissue platform: AK80-9 on a lead screw, its own position loop -------------
    platform_lead_m: float = 0.032  # high-helix screw: fast enough for the sudden 20 mm; 0 = ideal
    platform_screw_efficiency: float = 0.75  # high lead angle: not self-locking (> 0.5)
    platform_stage_mass_kg: float = 2.0  # stage + printed back surface + tissue
    platform_drag_nm: float = 0.02  # nut preload and seal drag at the screw
    platform_mount_stiffness_n_per_m: float = 50000.0  # stage, surface and fixture, in series
    platform_supply_v: float = 24.0  # paper: the same electronics, 24 V
    platform_kv_rpm_per_v: float = 100.0  # AK80-9 "KV100": back-EMF limits its speed
    # --- sensing --------------------------------------------------------------------
    current_noise_a: float = 0.02
    ft_rate_hz: float = 100.0
    ft_noise_n: float = 0.08  # Robotiq FT 300 datasheet: about 0.1 N in Fz
    ft_latency_s: float = 0.0085  # the 16-byte frame at 19200 baud (8.3 ms); filter apart
    ft_usb_latency_timer_s: float = 0.001  # USB-serial latency timer (low-latency mode); 0 = none
    ft_filter_hz: float = 50.0  # internal anti-alias low-pass (first order) for 100 Hz out
    ft_quantum_n: float = 0.01
    # --- emulated firmware and timing ---------------------------------------------
    command_latency_s: float = 1.0e-4
    reply_latency_s: float = 2.0e-4
    substep_s: float = 1.0e-4

    @property
    def gravity_n(self) -> float:
        return self.probe_mass_kg * 9.81 * math.cos(math.radians(self.probe_angle_deg))

    @property
    def force_per_amp(self) -> float:
        """The ideal static force per amp, N * K_t / r."""
        return self.gear_ratio * self.torque_constant_nm_per_a / self.pulley_radius_m

    @property
    def reflected_rotor_mass_kg(self) -> float:
        return self.rotor_inertia_kg_m2 * (self.gear_ratio / self.pulley_radius_m) ** 2

    def scaled(self, **factors: float) -> PlantParams:
        """A copy with the named parameters multiplied by factors (for robustness runs)."""
        return replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})


def parse_plant_params(t: Table, base: PlantParams | None = None) -> PlantParams:
    """Read a ``[plant]`` table: any field of PlantParams, positive numbers."""
    base = base or PlantParams()
    values: dict[str, Any] = {}
    for f in fields(PlantParams):
        if t.has(f.name):
            lo = -90.0 if f.name == "probe_angle_deg" else (
                -1e9 if f.name == "ambient_c" else 0.0)
            values[f.name] = t.number(f.name, min=lo)
    t.done()
    p = replace(base, **values)
    if not 0.0 <= p.start_position_m <= p.travel_m:
        raise t.fail("start_position_m", "must lie within the travel")
    if p.substep_s > 1e-3:
        raise t.fail("substep_s", "must be <= 1e-3 s for a stable integration")
    return p
