"""Two motor ids, one bus: each driver sees every status of its own motor and never the
other's, under load and while the other motor times out (issue 17)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from qdd_appliance import protocol
from qdd_appliance.errors import PlatformFault
from qdd_appliance.hardware.bus import BusConfig, open_bus, send_frame
from qdd_appliance.protocol import CanFrame, MotorStatus
from qdd_appliance.protocol.profiles import load_profile

from .twomotors import EFFECTOR_ID, TwoMotors, open_two

PERIOD_S = 0.001
PLATFORMS = [("ak80-9-servo", 105), ("ak80-9-mit-v1", 2)]


@pytest.fixture(params=PLATFORMS, ids=[p for p, _ in PLATFORMS])
def two(request: pytest.FixtureRequest) -> Iterator[TwoMotors]:
    profile, mid = request.param
    rig = open_two(profile, mid)
    try:
        rig.platform.home(period_s=PERIOD_S)
        rig.effector.zero()
        rig.clock.sleep_until(rig.clock.now() + PERIOD_S)  # both plants take their frames
        # the effector's end queued the whole homing (an MIT set-zero: a second of it)
        rig.effector.poll(max_frames=100_000)
        yield rig
    finally:
        rig.close()


def _tick(rig: TwoMotors, k: int, *, effector: bool = True, platform: bool = True) -> None:
    """One loop period: both commands go out together, then both drains."""
    if effector:
        rig.effector.command_current(0.3 * math.sin(k * 0.01))
    if platform:
        rig.platform.move_to(2.0 * math.sin(k * 0.005))
    rig.clock.sleep_until(rig.clock.now() + PERIOD_S)
    rig.effector.poll()
    if platform:
        rig.platform.motor.poll()
    plat = rig.platform.motor
    for drv, mid in ((rig.effector, EFFECTOR_ID), (plat, plat.motor_id)):
        assert drv.last_status is None or drv.last_status.motor_id == mid


def _own_counts_agree(rig: TwoMotors) -> None:
    """Every status each plant put on the bus reached its own driver, and only those."""
    assert rig.effector.counters.status == rig.effector_plant.firmware.counters.tx
    assert rig.platform.motor.counters.status == rig.platform_plant.firmware.counters.tx
    assert rig.effector.counters.malformed == rig.platform.motor.counters.malformed == 0


def test_frames_stay_apart_under_load(two: TwoMotors) -> None:
    # (an MIT motor ignores commands for a second after homing's set-zero: count from here)
    sent0 = two.platform.motor.counters.sent, two.effector.counters.sent
    rx0 = (two.platform_plant.firmware.counters.rx_valid,
           two.effector_plant.firmware.counters.rx_valid)
    for k in range(3000):  # 3 s at 1 kHz each: about 12 000 frames on the channel
        _tick(two, k)
    _own_counts_agree(two)
    # both answered nearly every command, and each driver saw (and set aside) the other's
    assert two.effector.counters.status > 2900
    assert two.platform.motor.counters.status > 2900
    assert two.effector.counters.foreign >= two.platform.motor.counters.status
    assert two.platform.motor.counters.foreign >= two.effector.counters.status
    # the platform's position is its own motor's, not the end-effector's
    assert abs(two.platform.position_mm() - two.platform.target_mm) < 3.0  # type: ignore[operator]
    # neither plant executed the other's commands
    assert (two.platform_plant.firmware.counters.rx_valid - rx0[0]
            == two.platform.motor.counters.sent - sent0[0] == 3000)
    assert (two.effector_plant.firmware.counters.rx_valid - rx0[1]
            == two.effector.counters.sent - sent0[1] == 3000)


def test_third_node_traffic_is_never_taken_as_either_status(two: TwoMotors) -> None:
    """Statuses of the neighbouring ids (extended and standard), commands to both motors
    from nobody's driver, on the same channel at every tick."""
    noise = open_bus(BusConfig("virtual", two.channel))
    prof = two.platform.profile
    others = [protocol.encode_status(load_profile("ak60-6-servo"),
                                     MotorStatus(mid, 9.0, 0.0, 9.0, 99.0, 0))
              for mid in (103, 106, 107)]
    # the next id up from the platform's reply id, all zeros (a status of motor 106, or MIT 3)
    others.append(CanFrame(two.platform.motor.reply_id + 1, bytes(8), prof.ids.extended))
    try:
        for k in range(1000):
            for frame in others:
                send_frame(noise, frame)
            _tick(two, k)
            assert two.platform.motor.last_status is not None
            assert two.platform.motor.last_status.temperature_c < 90.0  # never the noise's
            assert two.effector.last_status is not None
            assert two.effector.last_status.temperature_c < 90.0
    finally:
        noise.shutdown()
    _own_counts_agree(two)


def test_platform_times_out_while_the_effector_answers(two: TwoMotors) -> None:
    for k in range(200):
        _tick(two, k)
    two.platform_plant.faults.silent = True
    before = two.platform.motor.counters.status
    foreign_before = two.platform.motor.counters.foreign
    timeout = two.platform.settings.status_timeout_s
    with pytest.raises(PlatformFault, match="no status"):
        for k in range(200, 200 + int(2 * timeout / PERIOD_S)):
            _tick(two, k)
            two.platform.update()
    # the effector's statuses kept coming past the platform's driver: none taken as its own
    assert two.platform.motor.counters.status == before
    assert two.platform.motor.counters.foreign - foreign_before >= 50
    assert two.platform.fault is not None
    assert two.platform.motor.last_command == protocol.make_zero_current(
        two.platform.profile, two.platform.motor.motor_id)
    for k in range(400, 600):  # the effector carries on, the latched platform sends nothing
        _tick(two, k, platform=False)
        two.effector.check(0.01)
    _own_counts_agree(two)
    with pytest.raises(PlatformFault, match="reset"):
        two.platform.move_to(1.0)


def test_effector_times_out_while_the_platform_answers(two: TwoMotors) -> None:
    for k in range(200):
        _tick(two, k)
    two.effector_plant.faults.silent = True
    before = two.effector.counters.status
    for k in range(200, 400):
        _tick(two, k)
        two.platform.update()  # the platform stays healthy throughout
    assert two.effector.counters.status == before
    assert two.effector.status_age() >= 0.199
    assert two.platform.fault is None
    _own_counts_agree(two)


def test_a_second_node_on_the_effectors_own_id_shows_as_a_status_surplus(
        two: TwoMotors) -> None:
    """What the config's id-clash check prevents: a status on the driver's exact id cannot
    be told apart, but in query-reply mode the surplus over the commands gives it away."""
    noise = open_bus(BusConfig("virtual", two.channel))
    forged = protocol.encode_status(load_profile("ak60-6-servo"),
                                    MotorStatus(EFFECTOR_ID, 0.0, 0.0, 0.0, 25.0, 0))
    try:
        for k in range(100):
            send_frame(noise, forged)
            _tick(two, k)
    finally:
        noise.shutdown()
    assert two.effector.status_surplus() >= 99
    assert two.platform.motor.status_surplus() == 0
