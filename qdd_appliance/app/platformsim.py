"""A virtual AK80-9 tissue platform: the plant's own VirtualPlant on the platform's
profile and id, its rail standing in for the lead screw.

The plant's parameters are reshaped for a screw (no new model): the "pulley" is the
screw's lead over 2 pi, so the rail's metres are the stage's lift; the gear, rotor and
K_t are the AK80-9 profile's; the stage is the "probe" mass; the drive is stiff (no belt
stretch, no slip); the rail is long enough never to meet its end stops inside the soft
limits, and the tissue is out of reach. The firmware emulator runs the profile's own
position loop on it, so the host's frames are what a real platform would get.
"""

from __future__ import annotations

import math
from dataclasses import replace

import can

from ..plant.params import PlantParams
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile

#: the screw's rail: home in the middle of 400 mm, far inside the end stops
RAIL_M = 0.4
STAGE_KG = 2.0


def platform_params(profile: FirmwareProfile, lead_mm_per_rev: float) -> PlantParams:
    m = profile.motor
    return replace(
        PlantParams(),
        gear_ratio=m.gear_ratio,
        pulley_radius_m=lead_mm_per_rev / 1000.0 / (2.0 * math.pi),
        rotor_inertia_kg_m2=m.rotor_inertia_kg_m2,
        torque_constant_nm_per_a=m.torque_constant_nm_per_a,
        phase_resistance_ohm=m.phase_resistance_ohm,
        belt_stiffness_n_per_m=5.0e7, belt_damping_n_s_per_m=2.0e3,
        belt_slip_force_n=1.0e6, belt_tooth_pitch_m=0.0, tensioner_preload_n=1.0e6,
        frame_stiffness_n_per_m=0.0,
        probe_mass_kg=STAGE_KG, travel_m=RAIL_M, start_position_m=RAIL_M / 2,
        gearbox_coulomb_n=20.0, rail_coulomb_n=2.0, rail_viscous_n_s_per_m=20.0,
        surface_m=10.0,  # no tissue within reach
    )


def virtual_platform(bus: can.BusABC, profile: FirmwareProfile, motor_id: int,
                     lead_mm_per_rev: float, *, seed: int = 0) -> VirtualPlant:
    """The virtual platform motor answering on ``motor_id`` on ``bus``."""
    return VirtualPlant(bus, profile, motor_id=motor_id,
                        params=platform_params(profile, lead_mm_per_rev), seed=seed)


__all__ = ["platform_params", "virtual_platform"]
