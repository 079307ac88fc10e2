"""The lockstep rig: a virtual plant and the motor's driver on a fresh virtual CAN
channel, in simulated time. One builder for the benches and the tests' helpers, which
each wired bus, clock, plant and motor by hand.

The plant is built by the caller's ``plant`` function (it has the plant's parameters,
motion and seed), on the plant's end of the channel; the rig hooks it to the clock and
puts the driver on the other end. :meth:`LockstepRig.close` shuts both ends."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass

import can

from ..clock import LockstepClock
from ..hardware.bus import BusConfig, open_bus
from ..hardware.driver import AkMotor
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile


@dataclass(frozen=True)
class LockstepRig:
    clock: LockstepClock
    plant: VirtualPlant
    motor: AkMotor
    bus_cfg: BusConfig
    plant_bus: can.BusABC
    host_bus: can.BusABC

    def close(self) -> None:
        self.plant_bus.shutdown()
        self.host_bus.shutdown()


def lockstep_rig(profile: FirmwareProfile, motor_id: int,
                 plant: Callable[[can.BusABC], VirtualPlant], *,
                 bus: BusConfig | None = None, prefix: str = "rig") -> LockstepRig:
    """The rig on ``bus`` (default: a fresh virtual channel named ``prefix-<uuid>``)."""
    bus_cfg = bus or BusConfig("virtual", f"{prefix}-{uuid.uuid4().hex}")
    plant_bus, host_bus = open_bus(bus_cfg), open_bus(bus_cfg)
    try:
        clock = LockstepClock()
        sim = plant(plant_bus)
        clock.add_hook(sim.advance_to)
        motor = AkMotor(host_bus, profile, motor_id, clock=clock.now)
    except BaseException:
        plant_bus.shutdown()
        host_bus.shutdown()
        raise
    return LockstepRig(clock, sim, motor, bus_cfg, plant_bus, host_bus)


__all__ = ["LockstepRig", "lockstep_rig"]
