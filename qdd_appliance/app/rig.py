"""The rig: bus, clock, plant, motor and appliance, put together in one place. The
runner, the benches, the calibration bench and the tests' helpers build on it instead of
wiring them by hand.

- :func:`lockstep_rig`: a virtual plant and the motor's driver on a fresh virtual CAN
  channel, in simulated time. The plant is built by the caller's ``plant`` function (it
  has the plant's parameters, motion and seed), on the plant's end of the channel; the
  rig hooks it to the clock and puts the driver on the other end.
- :func:`configured_rig`: the same with the configured plant (``[sim]``: its
  parameters, motion and seed, any of them overridden).
- :meth:`LockstepRig.appliance`: the appliance on the rig's motor and clock.
- :func:`wire_centring`: the simulated arm that honours the appliance's centring
  requests (``[centring]``), on the plant, fed in-process (the appliance does it);
  :func:`wire_centring_to_process`: the same requests to the plant's own process,
  whose child hangs the arm (plant/process.py, plant/ipcarm.py).
- :func:`appliance_on`: real time and the device: the driver on a bus the caller opened
  (the device's, or one end of a plant's), and the appliance on it.

:meth:`LockstepRig.close` (or the ``with`` block) shuts both ends of the channel."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import can

from ..appliance.core import Appliance
from ..appliance.records import ForceSource
from ..clock import Clock, LockstepClock
from ..config.app import AppConfig
from ..hardware.bus import BusConfig, open_bus
from ..hardware.driver import AkMotor
from ..plant.centringarm import CentringArm, CentringArmParams
from ..plant.ipcarm import ArmRequestSender
from ..plant.params import PlantParams
from ..plant.sim import VirtualPlant
from ..plant.simulation import make_plant
from ..protocol.profiles import FirmwareProfile


@dataclass(frozen=True)
class LockstepRig:
    clock: LockstepClock
    plant: VirtualPlant
    motor: AkMotor
    bus_cfg: BusConfig
    plant_bus: can.BusABC
    host_bus: can.BusABC

    def appliance(self, cfg: AppConfig, force: ForceSource | None = None,
                  **parts: Any) -> Appliance:
        """The appliance on this rig's motor and clock, reading ``force`` (default: the
        plant's FT300). ``parts``: the Appliance's own keywords (controller, estimator,
        model, path_timer, estop)."""
        sensor = self.plant.ft300 if force is None else force
        app = Appliance(cfg, self.motor, sensor, self.clock, **parts)
        wire_centring(app, self.plant)
        return app

    def close(self) -> None:
        self.plant_bus.shutdown()
        self.host_bus.shutdown()

    def __enter__(self) -> LockstepRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def lockstep_rig(profile: FirmwareProfile, motor_id: int,
                 plant: Callable[[can.BusABC], VirtualPlant], *,
                 bus: BusConfig | None = None, prefix: str = "rig",
                 host: Callable[[can.BusABC, Clock], can.BusABC] | None = None
                 ) -> LockstepRig:
    """The rig on ``bus`` (default: a fresh virtual channel named ``prefix-<uuid>``).
    ``host`` wraps the motor's end of the channel (a TappedBus for a CAN log): the
    driver talks through what it returns; the rig still shuts the end it opened."""
    bus_cfg = bus or BusConfig("virtual", f"{prefix}-{uuid.uuid4().hex}")
    plant_bus, host_bus = open_bus(bus_cfg), open_bus(bus_cfg)
    try:
        clock = LockstepClock()
        sim = plant(plant_bus)
        clock.add_hook(sim.advance_to)
        motor_bus = host_bus if host is None else host(host_bus, clock)
        motor = AkMotor(motor_bus, profile, motor_id, clock=clock.now)
    except BaseException:
        plant_bus.shutdown()
        host_bus.shutdown()
        raise
    return LockstepRig(clock, sim, motor, bus_cfg, plant_bus, host_bus)


def configured_rig(cfg: AppConfig, profile: FirmwareProfile, *,
                   params: PlantParams | None = None, motion: str | None = None,
                   seed: int | None = None, prefix: str = "rig") -> LockstepRig:
    """The lockstep rig with the configured plant (make_plant: ``[sim]``'s parameters,
    motion and seed; ``params``, ``motion`` and ``seed`` replace the configured ones)."""
    s = cfg.sim
    sim = replace(s, motion=s.motion if motion is None else motion,
                  seed=s.seed if seed is None else seed)
    plant_cfg = replace(cfg, sim=sim)
    return lockstep_rig(profile, cfg.motor.motor_id,
                        lambda bus: make_plant(plant_cfg, bus, profile, params),
                        prefix=prefix)


def wire_centring(app: Appliance, plant: VirtualPlant,
                  arm: CentringArmParams | None = None) -> CentringArm | None:
    """In lockstep, the simulated arm takes the appliance's centring requests in-process,
    the values it would publish (the plant stays free of the link), so the run stays
    deterministic; None (nothing wired) when ``[centring]`` is off."""
    watch = app.centring
    if watch is None:
        return None
    plant.arm = honours = CentringArm(arm)
    watch.listeners.append(lambda r: honours.request(r.t, r.seq, r.distance_m, r.urgency))
    return honours


def wire_centring_to_process(app: Appliance, sender: ArmRequestSender) -> bool:
    """In real time on the plant's process: each centring request crosses to the child's
    arm as it is made (never blocking the loop: a full channel drops it, counted);
    False (nothing wired) when ``[centring]`` is off."""
    watch = app.centring
    if watch is None:
        return False
    watch.listeners.append(lambda r: sender.send(r.seq, r.distance_m, r.urgency))
    return True


def appliance_on(cfg: AppConfig, profile: FirmwareProfile, bus: can.BusABC, clock: Clock,
                 force: ForceSource, **parts: Any) -> Appliance:
    """Real time and the device: the configured motor's driver on ``bus``, on ``clock``,
    and the appliance on it (``parts`` as for :meth:`LockstepRig.appliance`)."""
    motor = AkMotor(bus, profile, cfg.motor.motor_id, clock=clock.now)
    return Appliance(cfg, motor, force, clock, **parts)


__all__ = ["LockstepRig", "appliance_on", "configured_rig", "lockstep_rig", "wire_centring",
           "wire_centring_to_process"]
