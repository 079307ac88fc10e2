"""The lockstep bench the plant, firmware, fault, driver and estimator tests share.

One virtual plant and one real driver on a private virtual bus, stepped 1 ms at a
time: poll (the statuses the driver decodes are kept), command, advance. With
``collect_forces`` each tick also keeps the FT300 samples; otherwise they are left for
the test to poll.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import can

from qdd_appliance.app.rig import lockstep_rig
from qdd_appliance.clock import LockstepClock
from qdd_appliance.hardware.bus import BusConfig, open_bus, recv_frame
from qdd_appliance.hardware.driver import AkMotor
from qdd_appliance.hardware.forcesample import ForceSample
from qdd_appliance.plant.faults import FaultHooks
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol import CanFrame, MotorStatus
from qdd_appliance.protocol.profiles import FirmwareProfile, load_profile

SERVO_ID = 104  # 0x68
DT = 0.001
#: probe horizontal, no tissue within reach, carriage in mid travel: free to move both ways
FREE_MID = {"surface_m": 10.0, "probe_angle_deg": 90.0, "start_position_m": 0.026}

Command = CanFrame | float | None


@dataclass
class Bench:
    profile: FirmwareProfile
    plant: VirtualPlant
    motor: AkMotor
    clock: LockstepClock
    host_bus: can.BusABC
    plant_bus: can.BusABC
    collect_forces: bool = False
    statuses: list[MotorStatus] = field(default_factory=list)
    forces: list[ForceSample] = field(default_factory=list)

    @property
    def faults(self) -> FaultHooks:
        return self.plant.faults

    def send(self, command: Command) -> None:
        if isinstance(command, CanFrame):
            self.motor.send(command)
        elif command is not None:
            self.motor.command_current(command)

    def tick(self, command: Command = None, dt: float = DT) -> None:
        """poll, command, advance ``dt``."""
        self.poll()
        self.send(command)
        self.clock.advance(dt)
        if self.collect_forces:
            self.forces += self.plant.ft300.poll()

    def run(self, ms: int, command: Command | Callable[[Bench], Command] = None) -> None:
        for _ in range(ms):
            self.tick(command(self) if callable(command) else command)
        self.poll()

    def poll(self) -> None:
        while (status := self.motor.poll()) is not None:
            self.statuses.append(status)

    def raw_frames(self) -> list[CanFrame]:
        """Frames waiting on the host side, read off the bus without the driver."""
        out = []
        while (got := recv_frame(self.host_bus, 0.0)) is not None:
            out.append(got[0])
        return out

    @property
    def true_position_rad(self) -> float:
        """True output-shaft angle relative to the firmware's origin."""
        fw = self.plant.firmware
        return self.plant.state.theta / fw.p.gear_ratio - fw.origin_rad

    @property
    def out_deg(self) -> float:
        return math.degrees(self.true_position_rad)

    def assert_ends_at_zero(self) -> None:
        """The last command on the bus was zero current, and the motor obeyed it."""
        assert self.motor.last_command_current_a == 0.0
        self.run(20)
        assert abs(self.plant.state.current_a) < 0.05

    @contextmanager
    def other_commander(self, amps: float = 0.3) -> Iterator[None]:
        """Another sender on this bus commanding the same motor at every plant step, as
        a running appliance would."""
        bus = open_bus(BusConfig("virtual", self.host_bus.channel_id))
        try:
            other = AkMotor(bus, self.profile, self.motor.motor_id, clock=self.clock.now)
            self.clock.add_hook(lambda _t: other.command_current(amps))
            yield
        finally:
            bus.shutdown()

    def close(self) -> None:
        self.host_bus.shutdown()
        self.plant_bus.shutdown()


def open_bench(profile: str = "ak60-6-servo", motor_id: int | None = None, *, seed: int = 1,
               params: PlantParams | None = None, collect_forces: bool = False,
               plant_at_default_id: bool = False) -> Bench:
    """A bench on a fresh virtual channel. The driver talks to ``motor_id`` (None: the
    profile's default); the plant answers there too, or at the profile's default id
    with ``plant_at_default_id`` (the firmware tests address other ids on purpose)."""
    prof = load_profile(profile)
    mid = prof.motor.default_motor_id if motor_id is None else motor_id
    rig = lockstep_rig(prof, mid, lambda bus: VirtualPlant(
        bus, prof, motor_id=prof.motor.default_motor_id if plant_at_default_id else mid,
        params=params or PlantParams(), seed=seed), prefix="test")
    return Bench(prof, rig.plant, rig.motor, rig.clock, rig.host_bus, rig.plant_bus,
                 collect_forces)


MakeBench = Callable[..., Bench]


@contextmanager
def bench_factory(*, seed: int, collect_forces: bool) -> Iterator[MakeBench]:
    """``make(profile, motor_id=SERVO_ID, **plant_params)`` benches, all closed at exit."""
    opened: list[Bench] = []

    def make(profile: str = "ak60-6-servo", motor_id: int = SERVO_ID, *,
             seed: int = seed, **params: float) -> Bench:
        b = open_bench(profile, motor_id, seed=seed, params=PlantParams(**params),
                       collect_forces=collect_forces, plant_at_default_id=True)
        opened.append(b)
        return b

    try:
        yield make
    finally:
        for b in opened:
            b.close()
