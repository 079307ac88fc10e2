"""The motor driver on a real python-can virtual bus."""

from __future__ import annotations

import math
import uuid

import can
import pytest

from qdd_appliance import protocol
from qdd_appliance.clock import LockstepClock
from qdd_appliance.errors import BusError, EncodeError, MotorFault, StatusTimeout
from qdd_appliance.hardware.bus import BusConfig, open_bus
from qdd_appliance.hardware.driver import AkMotor, CommandRangeError
from qdd_appliance.protocol import CanFrame, MotorStatus
from qdd_appliance.protocol.profiles import load_profile

from .conftest import Bench

PROF = load_profile("ak60-6-servo")


def _pair(own: bool = False) -> tuple[can.BusABC, can.BusABC, BusConfig]:
    cfg = BusConfig("virtual", f"drv-{uuid.uuid4().hex}")
    return open_bus(cfg, receive_own_messages=own), open_bus(cfg), cfg


def _status(motor_id: int = 0x68, error: int = 0) -> CanFrame:
    return protocol.encode_status(PROF, MotorStatus(motor_id, 0.5, 1.0, 2.0, 30.0, error))


def test_status_is_matched_on_the_full_arbitration_id() -> None:
    host, other, _ = _pair()
    clock = LockstepClock()
    m = AkMotor(host, PROF, 0x68, clock=clock.now)
    try:
        from qdd_appliance.hardware.bus import send_frame
        send_frame(other, _status(0x69))  # another motor's status
        send_frame(other, CanFrame(0x0168, b"\x00\x00\x00\x00", True))  # a command to us
        send_frame(other, CanFrame(0x68, _status().data, False))  # standard id, same low byte
        assert m.poll() is None
        assert m.counters.foreign == 3
        send_frame(other, _status(0x68))
        st = m.poll()
        assert st is not None and st.motor_id == 0x68
        assert st.current_a == pytest.approx(2.0)
    finally:
        host.shutdown()
        other.shutdown()


def test_own_command_echoes_are_never_status() -> None:
    host, other, _ = _pair(own=True)
    m = AkMotor(host, PROF, 0x68, clock=LockstepClock().now)
    try:
        for amps in (0.0, 1.0, -1.0):
            m.command_current(amps)
        assert m.poll() is None
        assert m.counters.foreign == 3 and m.counters.status == 0
    finally:
        host.shutdown()
        other.shutdown()


def test_malformed_frame_on_reply_id_is_counted_not_raised() -> None:
    host, other, _ = _pair()
    m = AkMotor(host, PROF, 0x68, clock=LockstepClock().now)
    try:
        from qdd_appliance.hardware.bus import send_frame
        send_frame(other, CanFrame(0x2968, b"\x01\x02\x03", True))
        assert m.poll() is None
        assert m.counters.malformed == 1
    finally:
        host.shutdown()
        other.shutdown()


def test_status_age_and_check(bench: Bench) -> None:
    m = bench.motor
    assert math.isinf(m.status_age())
    with pytest.raises(StatusTimeout):
        m.check(0.05)
    bench.tick(0.0)
    bench.tick(0.0)
    assert m.status_age() == pytest.approx(0.001, abs=1e-9)  # read, then one tick passed
    bench.plant.faults.silent = True
    for _ in range(30):
        bench.tick(0.0)
    assert m.status_age() == pytest.approx(0.031, abs=0.0015)
    with pytest.raises(StatusTimeout, match="no status from motor 104"):
        m.check(0.02)


def test_motor_error_code_raises_motor_fault(bench: Bench) -> None:
    bench.plant.faults.error_code = 5
    for _ in range(3):
        bench.tick(0.0)
    with pytest.raises(MotorFault, match="encoder fault") as info:
        bench.motor.check(0.05)
    assert info.value.error_code == 5


@pytest.mark.parametrize("amps", [100.0, -11.3, math.nan, math.inf, -math.inf])
def test_bad_current_command_sends_zero_then_raises(bench: Bench, amps: float) -> None:
    bench.motor.command_current(2.0)
    with pytest.raises(EncodeError) as info:
        bench.motor.command_current(amps)
    if math.isfinite(amps):
        assert isinstance(info.value, CommandRangeError)
        assert "11.2" in str(info.value)
    last = bench.motor.last_command
    assert last is not None and last.data == b"\x00\x00\x00\x00"
    assert last.arbitration_id == 0x168
    # and the plant agrees: the motor is not energised
    for _ in range(5):
        bench.tick()
    assert abs(bench.plant.state.current_a) < 0.01


def test_send_on_a_closed_bus_is_a_bus_error() -> None:
    host, other, _ = _pair()
    m = AkMotor(host, PROF, 0x68, clock=LockstepClock().now)
    other.shutdown()
    host.shutdown()
    with pytest.raises(BusError):
        m.zero()
    assert m.safe_zero() is False


def test_open_bus_refuses_unsupported_interfaces() -> None:
    with pytest.raises(BusError, match="udp_multicast"):
        open_bus(BusConfig("udp_multicast", "239.0.0.1"))
    with pytest.raises(BusError, match="cannot open socketcan"):
        open_bus(BusConfig("socketcan", "can-does-not-exist"))


def test_mit_profile_current_command_is_zero_gain_torque(bench: Bench) -> None:
    prof = load_profile("ak60-6-mit-v1")
    frame = protocol.make_current_command(prof, 1, 1.0)
    cmd = protocol.decode_command(prof, frame)
    assert isinstance(cmd, protocol.MitCommand)
    assert cmd.kp == 0.0 and cmd.kd == 0.0
    assert cmd.torque_nm == pytest.approx(prof.motor.output_torque_per_amp, abs=0.01)
