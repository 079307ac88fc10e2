"""Building the virtual plant from configuration (sim configs and benchmarks)."""

from __future__ import annotations

import can

from ..config.app import AppConfig
from ..protocol.profiles import FirmwareProfile
from .disturbance import make_disturbance
from .params import PlantParams
from .sim import VirtualPlant


def make_plant(cfg: AppConfig, bus: can.BusABC, profile: FirmwareProfile,
               params: PlantParams | None = None) -> VirtualPlant:
    s = cfg.sim
    disturbance = make_disturbance(s.motion, csv_path=s.motion_csv, start_s=s.motion_start_s)
    return VirtualPlant(bus, profile, motor_id=cfg.motor.motor_id,
                        params=params or s.params, disturbance=disturbance, seed=s.seed)
