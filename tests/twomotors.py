"""Two motors on one python-can virtual channel, in lockstep: the end-effector's AK60-6
(its VirtualPlant) and the tissue platform's AK80-9 (app.platformsim), each with its own
plant end and host end of the same channel."""

from __future__ import annotations

import uuid
from dataclasses import dataclass

import can

from qdd_appliance.app.platformsim import virtual_platform
from qdd_appliance.clock import LockstepClock
from qdd_appliance.hardware.bus import BusConfig, open_bus
from qdd_appliance.hardware.driver import AkMotor
from qdd_appliance.hardware.platform import PlatformSettings, TissuePlatform
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol.profiles import load_profile

EFFECTOR_ID = 104


@dataclass
class TwoMotors:
    clock: LockstepClock
    effector_plant: VirtualPlant
    platform_plant: VirtualPlant
    effector: AkMotor
    platform: TissuePlatform
    buses: list[can.BusABC]
    channel: str

    def close(self) -> None:
        self.platform.close()
        self.effector.safe_zero()
        for b in self.buses:
            b.shutdown()


def open_two(platform_profile: str = "ak80-9-servo", platform_id: int = 105,
             settings: PlatformSettings | None = None) -> TwoMotors:
    cfg = BusConfig("virtual", f"two-{uuid.uuid4().hex}")
    buses = [open_bus(cfg) for _ in range(4)]
    clock = LockstepClock()
    eff_prof, plat_prof = load_profile("ak60-6-servo"), load_profile(platform_profile)
    settings = settings or PlatformSettings()
    eff_plant = VirtualPlant(buses[0], eff_prof, motor_id=EFFECTOR_ID, seed=1)
    plat_plant = virtual_platform(buses[1], plat_prof, platform_id, settings.lead_mm_per_rev)
    clock.add_hook(eff_plant.advance_to)
    clock.add_hook(plat_plant.advance_to)
    effector = AkMotor(buses[2], eff_prof, EFFECTOR_ID, clock=clock.now)
    platform = TissuePlatform(buses[3], plat_prof, platform_id, settings, clock)
    return TwoMotors(clock, eff_plant, plat_plant, effector, platform, buses, cfg.channel)
