"""The configured motor for the one-shot commands (``qdd status``, ``qdd calibrate``):
the device's on its bus, or with ``sim.enabled`` one on a virtual plant in this process.
Kept apart from :mod:`qdd_appliance.plant.simulation`, which the plant's own child process
imports: this module brings in the appliance's force sources."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, replace

from ..appliance.records import ForceSource, NoForceSensor
from ..clock import LockstepClock
from ..config.app import AppConfig
from ..errors import ConfigError
from ..hardware.bus import open_bus
from ..hardware.driver import AkMotor
from ..plant.params import PlantParams
from ..plant.sim import RealtimePlantThread
from ..plant.simulation import make_plant
from ..protocol.profiles import FirmwareProfile
from .forcesource import device_force_source


@dataclass(frozen=True, slots=True)
class Configured:
    """The configured motor, and the force sensor when one was asked for."""

    motor: AkMotor
    sensor: ForceSource


@contextmanager
def configured_motor(cfg: AppConfig, profile: FirmwareProfile, *, clock: Callable[[], float],
                     plant_params: PlantParams | None = None, still: bool = False,
                     sensor: bool = False, lockstep: LockstepClock | None = None
                     ) -> Iterator[Configured]:
    """The configured motor on the configured bus, closed at exit. With ``sim.enabled``
    a virtual plant (``plant_params``, default the config's; ``still``: no tissue
    motion) runs in this process, in real time, for as long as the block lasts; with
    ``lockstep`` (sim only) it is stepped by that clock instead, in simulated time.

    ``sensor``: also the force sensor, the plant's FT300 with a sim config, the
    device's (``[ft300]``, streaming, tared if so configured) otherwise; a device
    without one enabled is refused. Without ``sensor``: :class:`NoForceSensor`."""
    if sensor and not cfg.sim.enabled and not cfg.ft300.enabled:  # before any bus opens
        raise ConfigError("this needs the FT300: set [ft300] enabled = true and its port",
                          key="ft300.enabled")
    with ExitStack() as stack:
        bus = open_bus(cfg.bus)
        stack.callback(bus.shutdown)
        motor = AkMotor(bus, profile, cfg.motor.motor_id, clock=clock)
        force: ForceSource = NoForceSensor()
        if cfg.sim.enabled:
            plant_bus = open_bus(cfg.bus)
            stack.callback(plant_bus.shutdown)
            sim = replace(cfg, sim=replace(cfg.sim, motion="none")) if still else cfg
            plant = make_plant(sim, plant_bus, profile, plant_params)
            if lockstep is not None:
                lockstep.add_hook(plant.advance_to)
            else:
                stack.enter_context(RealtimePlantThread(plant))
            if sensor:
                force = plant.ft300
        elif sensor:
            force, _ = device_force_source(stack, cfg, clock)
        yield Configured(motor, force)


__all__ = ["Configured", "configured_motor"]
