"""Homing the tissue platform at an end of its screw (servo firmware, speed mode)."""

from __future__ import annotations

import dataclasses
import uuid
from collections.abc import Iterator

import pytest

from qdd_appliance import protocol
from qdd_appliance.app.platformsim import platform_params
from qdd_appliance.clock import LockstepClock
from qdd_appliance.errors import ConfigError, PlatformFault
from qdd_appliance.hardware.bus import BusConfig, open_bus
from qdd_appliance.hardware.platform import PlatformSettings, TissuePlatform
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol.profiles import load_profile

MID = 105
START_M = 0.030  # 30 mm above the low end stop (the rail's x = 0)


class EndRig:
    def __init__(self, profile: str = "ak80-9-servo", **kw: float) -> None:
        cfg = BusConfig("virtual", f"home-{uuid.uuid4().hex}")
        self.buses = open_bus(cfg), open_bus(cfg)
        self.prof = load_profile(profile)
        self.clock = LockstepClock()
        params = dataclasses.replace(platform_params(self.prof, 32.0), start_position_m=START_M)
        self.plant = VirtualPlant(self.buses[0], self.prof, motor_id=MID, params=params)
        self.clock.add_hook(self.plant.advance_to)
        self.peak_stop_n = 0.0
        self.clock.add_hook(self._watch)
        self.platform = TissuePlatform(self.buses[1], self.prof, MID,
                                       PlatformSettings(**kw), self.clock)  # type: ignore[arg-type]

    def _watch(self, _t: float) -> None:
        self.peak_stop_n = max(self.peak_stop_n, abs(self.plant.state.endstop_n))

    def close(self) -> None:
        self.platform.close()
        for b in self.buses:
            b.shutdown()


@pytest.fixture
def end_rig() -> Iterator[EndRig]:
    r = EndRig()
    try:
        yield r
    finally:
        r.close()


def test_homing_at_the_low_end_backs_off_to_home(end_rig: EndRig) -> None:
    end_mm = end_rig.platform.home_at_end(-1)
    assert end_mm == -20.0
    assert end_rig.platform.position_mm() == pytest.approx(0.0, abs=0.5)
    # home is 20 mm above where the stop held the stage (the virtual stop gives a little)
    assert end_rig.plant.state.x == pytest.approx(0.020, abs=0.003)
    assert 0.0 < end_rig.peak_stop_n < 600.0  # found by the current's rise, not by force
    for _ in range(1000):  # 2 s: the firmware's position loop rings before it settles
        end_rig.platform.move_to(10.0)
        end_rig.clock.sleep_until(end_rig.clock.now() + 0.002)
        pos = end_rig.platform.position_mm(end_rig.platform.update())
    assert pos == pytest.approx(10.0, abs=0.5)


def test_no_end_within_the_travel_latches_at_zero_current() -> None:
    r = EndRig(home_max_travel_mm=5.0)
    try:
        with pytest.raises(PlatformFault, match="no end within 5 mm"):
            r.platform.home_at_end(-1)
        assert r.platform.motor.last_command == protocol.make_zero_current(r.prof, MID)
        assert r.peak_stop_n == 0.0
    finally:
        r.close()


def test_a_silent_motor_while_creeping_latches(end_rig: EndRig) -> None:
    end_rig.clock.add_hook(lambda t: setattr(end_rig.plant.faults, "silent", t > 1.0))
    with pytest.raises(PlatformFault, match="homing: no status"):
        end_rig.platform.home_at_end(-1)
    assert end_rig.platform.motor.last_command == protocol.make_zero_current(end_rig.prof, MID)


def test_refused_where_it_cannot_be_done() -> None:
    r = EndRig("ak80-9-mit-v1")
    try:
        with pytest.raises(ConfigError, match="servo firmware"):
            r.platform.home_at_end(-1)
    finally:
        r.close()
    r = EndRig(min_mm=-25.0)  # the soft limit would reach into the end
    try:
        with pytest.raises(ConfigError, match="inside the homing backoff") as exc:
            r.platform.home_at_end(-1)
        assert exc.value.key == "min_mm"
        assert r.platform.motor.counters.sent == 0
    finally:
        r.close()
