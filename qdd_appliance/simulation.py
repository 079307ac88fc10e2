"""Building the virtual plant from configuration (sim configs and benchmarks), and the
configured motor for the one-shot commands: the device's, or one on an in-process plant."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import replace

import can

from .bus import open_bus
from .config import AppConfig
from .driver import AkMotor
from .plant.disturbance import make_disturbance
from .plant.params import PlantParams
from .plant.sim import RealtimePlantThread, VirtualPlant
from .profiles import FirmwareProfile


def make_plant(cfg: AppConfig, bus: can.BusABC, profile: FirmwareProfile,
               params: PlantParams | None = None) -> VirtualPlant:
    s = cfg.sim
    disturbance = make_disturbance(s.motion, csv_path=s.motion_csv, start_s=s.motion_start_s)
    return VirtualPlant(bus, profile, motor_id=cfg.motor.motor_id,
                        params=params or s.params, disturbance=disturbance, seed=s.seed)


@contextmanager
def configured_motor(cfg: AppConfig, profile: FirmwareProfile, *, clock: Callable[[], float],
                     plant_params: PlantParams | None = None, still: bool = False
                     ) -> Iterator[AkMotor]:
    """The configured motor on the configured bus, closed at exit. With ``sim.enabled``
    a virtual plant (``plant_params``, default the config's; ``still``: no tissue
    motion) runs in this process, in real time, for as long as the block lasts."""
    with ExitStack() as stack:
        bus = open_bus(cfg.bus)
        stack.callback(bus.shutdown)
        motor = AkMotor(bus, profile, cfg.motor.motor_id, clock=clock)
        if cfg.sim.enabled:
            plant_bus = open_bus(cfg.bus)
            stack.callback(plant_bus.shutdown)
            sim = replace(cfg, sim=replace(cfg.sim, motion="none")) if still else cfg
            stack.enter_context(RealtimePlantThread(
                make_plant(sim, plant_bus, profile, plant_params)))
        yield motor
