"""The tissue-platform driver against a virtual AK80-9 on a real virtual CAN bus."""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import can
import pytest

from qdd_appliance import protocol
from qdd_appliance.app.platformsim import virtual_platform
from qdd_appliance.clock import LockstepClock
from qdd_appliance.errors import ConfigError, MotorError, PlatformFault, TravelLimitError
from qdd_appliance.hardware.bus import BusConfig, open_bus
from qdd_appliance.hardware.platform import PlatformSettings, TissuePlatform
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol.profiles import load_profile

MID = 105
DT = 0.002


@dataclass
class Rig:
    clock: LockstepClock
    plant: VirtualPlant
    platform: TissuePlatform
    buses: tuple[can.BusABC, can.BusABC]

    def step(self, target_mm: float) -> float:
        self.platform.move_to(target_mm)
        self.clock.sleep_until(self.clock.now() + DT)
        return self.platform.position_mm(self.platform.update())

    def zero_frame(self) -> protocol.CanFrame:
        return protocol.make_zero_current(self.platform.profile, MID)


def _open(profile: str = "ak80-9-servo", **kw: object) -> Rig:
    cfg = BusConfig("virtual", f"plat-{uuid.uuid4().hex}")
    pb, hb = open_bus(cfg), open_bus(cfg)
    clock = LockstepClock()
    settings = PlatformSettings(**kw)  # type: ignore[arg-type]
    plant = virtual_platform(pb, load_profile(profile), MID, settings.lead_mm_per_rev)
    clock.add_hook(plant.advance_to)
    return Rig(clock, plant, TissuePlatform(hb, load_profile(profile), MID, settings, clock),
               (pb, hb))


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = _open()
    try:
        r.platform.home()
        yield r
    finally:
        r.platform.close()
        for b in r.buses:
            b.shutdown()


@pytest.mark.parametrize(("profile", "mode"), [("ak80-9-servo", "position"),
                                               ("ak80-9-servo", "position-velocity"),
                                               ("ak80-9-mit-v1", "position")])
def test_moves_to_a_target_in_each_mode(profile: str, mode: str) -> None:
    r = _open(profile, mode=mode)
    try:
        r.platform.home()
        for _ in range(1000):  # 2 s
            pos = r.step(10.0)
        assert pos == pytest.approx(10.0, abs=0.5)
        # the plant's rail is the screw: its lift agrees with what the status says
        lift_mm = (r.plant.state.x - r.plant.params.start_position_m) * 1000.0
        assert lift_mm == pytest.approx(pos, abs=0.5)
    finally:
        r.platform.close()
        for b in r.buses:
            b.shutdown()


def test_target_outside_the_soft_limits_is_refused_and_nothing_sent(rig: Rig) -> None:
    sent = rig.platform.motor.counters.sent
    for bad in (25.01, -15.5, math.nan, math.inf, True):
        with pytest.raises(TravelLimitError):
            rig.platform.move_to(bad)
    assert rig.platform.motor.counters.sent == sent
    assert rig.platform.fault is None  # a refused target is not a fault
    rig.step(25.0)  # the limit itself is inside


def test_move_before_home_is_refused() -> None:
    r = _open()
    try:
        with pytest.raises(MotorError, match="not homed"):
            r.platform.move_to(1.0)
        assert r.platform.motor.counters.sent == 0
    finally:
        r.platform.close()
        for b in r.buses:
            b.shutdown()


def test_home_is_where_it_stands(rig: Rig) -> None:
    for _ in range(500):
        rig.step(5.0)
    rig.platform.home()
    assert rig.platform.position_mm() == pytest.approx(0.0, abs=1e-9)
    for _ in range(500):
        pos = rig.step(5.0)
    assert pos == pytest.approx(5.0, abs=0.5)
    lift_mm = (rig.plant.state.x - rig.plant.params.start_position_m) * 1000.0
    assert lift_mm == pytest.approx(10.0, abs=1.0)


def test_status_timeout_latches_until_reset(rig: Rig) -> None:
    for _ in range(50):
        rig.step(3.0)
    rig.plant.faults.silent = True
    with pytest.raises(PlatformFault, match="no status"):
        for _ in range(200):
            rig.step(3.0)
    assert rig.platform.motor.last_command == rig.zero_frame()
    assert rig.clock.now() < 0.1 + 50 * DT + rig.platform.settings.status_timeout_s + 2 * DT
    with pytest.raises(PlatformFault, match="reset"):
        rig.platform.move_to(3.0)
    with pytest.raises(PlatformFault, match="reset refused"):
        rig.platform.reset(timeout_s=0.05)  # still silent: stays latched
    assert rig.platform.fault is not None
    rig.plant.faults.silent = False
    rig.platform.reset()
    assert rig.platform.fault is None
    rig.step(3.0)


@pytest.mark.parametrize(("fault", "value", "match", "target"), [
    ("error_code", 2, "over-current", 1.0),
    # pushed or slipped past a limit (here: the encoder reads 30 mm further on)
    ("encoder_offset_rad", 2 * math.pi * 30.0 / 32.0, "past the soft limits", 20.0),
])
def test_a_fault_latches_until_reset(rig: Rig, fault: str, value: float, match: str,
                                     target: float) -> None:
    rig.step(target)
    setattr(rig.plant.faults, fault, value)
    with pytest.raises(PlatformFault, match=match):
        for _ in range(5):
            rig.step(target)
    assert rig.platform.motor.last_command == rig.zero_frame()
    rig.plant.faults.clear()
    rig.platform.reset()
    rig.step(target)


def test_with_block_sends_zero_on_an_exception(rig: Rig) -> None:
    with pytest.raises(RuntimeError), rig.platform:
        rig.step(2.0)
        raise RuntimeError("operator code failed")
    assert rig.platform.motor.last_command == rig.zero_frame()


def test_close_always_sends_zero_even_when_faulted(rig: Rig) -> None:
    rig.plant.faults.silent = True
    with pytest.raises(PlatformFault):
        for _ in range(100):
            rig.step(1.0)
    sent = rig.platform.motor.counters.sent
    assert rig.platform.close()
    assert rig.platform.motor.counters.sent == sent + 1
    assert rig.platform.motor.last_command == rig.zero_frame()


def test_close_on_a_dead_bus_does_not_raise(rig: Rig) -> None:
    rig.buses[1].shutdown()
    assert rig.platform.close() is False


def test_silent_motor_at_home_latches() -> None:
    r = _open()
    try:
        r.plant.faults.silent = True
        with pytest.raises(PlatformFault, match="homing"):
            r.platform.home(timeout_s=0.05)
        with pytest.raises(PlatformFault, match="reset"):
            r.platform.home()
    finally:
        r.platform.close()
        for b in r.buses:
            b.shutdown()


@pytest.mark.parametrize(("kw", "key"), [({"lead_mm_per_rev": 0.0}, "lead_mm_per_rev"),
                                         ({"min_mm": 1.0}, "min_mm"),
                                         ({"status_timeout_s": 0.0}, "status_timeout_s"),
                                         ({"mode": "torque"}, "mode")])
def test_bad_settings_name_the_key(kw: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as exc:
        PlatformSettings(**kw)  # type: ignore[arg-type]
    assert exc.value.key == key
