"""Golden-byte tests of servo mode: the notes' example frames, clamping and the status frame.

Expected bytes by hand from the notes, not by the codec (see tests/goldenhelp.py).
"""

from __future__ import annotations

import math
import struct

import pytest

from qdd_appliance import protocol
from qdd_appliance.errors import EncodeError, ProtocolError
from qdd_appliance.protocol import CanFrame, MotorStatus, ServoCommand, ServoPacket
from qdd_appliance.protocol.profiles import FirmwareProfile
from qdd_appliance.protocol.servo import status_id

from .goldenhelp import MIT_V3, MOTOR, SERVO, h

# --- servo mode: the notes' example frames -------------------------------------------------


def test_duty_example() -> None:
    # 0.2 * 100000 = 20000 = 0x00004E20, packet 0 -> id (0 << 8) | 0x68
    f = protocol.make_duty(SERVO, MOTOR, 0.2)
    assert f == CanFrame(0x0068, h("00 00 4E 20"), True)


def test_current_example() -> None:
    # 4 A = 4000 mA = 0x00000FA0, packet 1 -> id (1 << 8) | 0x68 = 0x168
    f = protocol.make_current(SERVO, MOTOR, 4.0)
    assert f.arbitration_id == 0x168
    assert f.is_extended
    assert f.data == h("00 00 0F A0")


def test_current_brake_frame() -> None:
    # 2.5 A = 2500 mA = 0x000009C4, packet 2 -> id 0x268
    assert protocol.make_current_brake(SERVO, MOTOR, 2.5) == CanFrame(0x268, h("00 00 09 C4"),
                                                                       True)


def test_rpm_example() -> None:
    # 5000 ERPM = 0x00001388, packet 3 -> id 0x368
    assert protocol.make_rpm(SERVO, MOTOR, 5000.0) == CanFrame(0x368, h("00 00 13 88"), True)


def test_rpm_negative() -> None:
    # -5000 = two's complement 0xFFFFEC78
    assert protocol.make_rpm(SERVO, MOTOR, -5000.0).data == h("FF FF EC 78")


def test_position_example() -> None:
    # 600 deg * 10000 = 6000000 = 0x005B8D80, packet 4 -> id 0x468
    assert protocol.make_position(SERVO, MOTOR, 600.0) == CanFrame(0x468, h("00 5B 8D 80"), True)


def test_position_velocity_example() -> None:
    # 1000 deg * 10000 = 10000000 = 0x00989680; 10000 ERPM / 10 = 1000 = 0x03E8;
    # 10000 ERPM/s / 10 = 1000 = 0x03E8. Packet 6 -> id 0x668, DLC 8.
    f = protocol.make_position_velocity(SERVO, MOTOR, 1000.0, 10000.0, 10000.0)
    assert f == CanFrame(0x668, h("00 98 96 80 03 E8 03 E8"), True)


@pytest.mark.parametrize(("mode", "data"), [(0, b"\x00"), (1, b"\x01")])
def test_set_origin(mode: int, data: bytes) -> None:
    # packet 5 -> id 0x568, one byte: 0 temporary, 1 permanent
    assert protocol.make_set_origin(SERVO, MOTOR, mode) == CanFrame(0x568, data, True)


def test_set_origin_default_is_temporary() -> None:
    assert protocol.make_set_origin(SERVO, MOTOR).data == b"\x00"


@pytest.mark.parametrize("mode", [2, 3, -1, 255, True])
def test_set_origin_refuses_modes_not_in_profile(mode: int) -> None:
    assert SERVO.servo is not None
    assert SERVO.servo.origin_modes == (0, 1)
    with pytest.raises(EncodeError):
        protocol.make_set_origin(SERVO, MOTOR, mode)


def test_set_origin_decode_refuses_mode_2() -> None:
    with pytest.raises(ProtocolError):
        protocol.decode_command(SERVO, CanFrame(0x568, b"\x02", True))


@pytest.mark.parametrize(
    ("frame", "expected"),
    [
        (CanFrame(0x0068, h("00 00 4E 20"), True), ServoCommand(ServoPacket.DUTY, MOTOR, 0.2)),
        (CanFrame(0x168, h("00 00 0F A0"), True), ServoCommand(ServoPacket.CURRENT, MOTOR, 4.0)),
        (CanFrame(0x368, h("00 00 13 88"), True), ServoCommand(ServoPacket.RPM, MOTOR, 5000.0)),
        (CanFrame(0x468, h("00 5B 8D 80"), True),
         ServoCommand(ServoPacket.POSITION, MOTOR, 600.0)),
        (CanFrame(0x668, h("00 98 96 80 03 E8 03 E8"), True),
         ServoCommand(ServoPacket.POSITION_VELOCITY, MOTOR, 1000.0, 10000.0, 10000.0)),
        (CanFrame(0x568, h("01"), True), ServoCommand(ServoPacket.SET_ORIGIN, MOTOR, 1.0)),
    ],
)
def test_servo_examples_decode(frame: CanFrame, expected: ServoCommand) -> None:
    got = protocol.decode_command(SERVO, frame)
    assert isinstance(got, ServoCommand)
    assert got.packet is expected.packet
    assert got.motor_id == expected.motor_id
    assert got.value == pytest.approx(expected.value, abs=1e-12)
    assert got.speed_erpm == pytest.approx(expected.speed_erpm)
    assert got.accel_erpm_s2 == pytest.approx(expected.accel_erpm_s2)


# --- servo clamping ---------------------------------------------------------------------------


def test_current_clamps_positive() -> None:
    # 100 A is beyond current_max_a = 60 A: +60000 mA = 0x0000EA60, never wrapped
    f = protocol.make_current(SERVO, MOTOR, 100.0)
    assert f.data == h("00 00 EA 60")
    assert struct.unpack(">i", f.data)[0] == 60000


def test_current_clamps_negative() -> None:
    # -60000 = 0xFFFF15A0
    f = protocol.make_current(SERVO, MOTOR, -100.0)
    assert f.data == h("FF FF 15 A0")
    assert struct.unpack(">i", f.data)[0] == -60000


def test_current_huge_values_clamp() -> None:
    assert struct.unpack(">i", protocol.make_current(SERVO, MOTOR, 1e300).data)[0] == 60000
    assert struct.unpack(">i", protocol.make_current(SERVO, MOTOR, -1e300).data)[0] == -60000


@pytest.mark.parametrize("amps", [-0.001, -5.0, -1e9])
def test_brake_current_negative_is_zero(amps: float) -> None:
    assert protocol.make_current_brake(SERVO, MOTOR, amps).data == h("00 00 00 00")


def test_brake_current_clamps_high() -> None:
    assert protocol.make_current_brake(SERVO, MOTOR, 70.0).data == h("00 00 EA 60")


def test_duty_clamps_to_duty_max() -> None:
    # duty_max 0.95 -> 95000 = 0x00017318
    assert protocol.make_duty(SERVO, MOTOR, 2.0).data == h("00 01 73 18")
    assert protocol.make_duty(SERVO, MOTOR, -2.0).data == struct.pack(">i", -95000)


def test_rpm_clamps() -> None:
    # erpm_max 100000 = 0x000186A0
    assert protocol.make_rpm(SERVO, MOTOR, 1e6).data == h("00 01 86 A0")


def test_position_clamps() -> None:
    # 36000 deg * 10000 = 360000000 = 0x15752A00
    assert protocol.make_position(SERVO, MOTOR, 1e9).data == h("15 75 2A 00")
    assert protocol.make_position(SERVO, MOTOR, -1e9).data == struct.pack(">i", -360000000)


def test_position_velocity_clamps() -> None:
    # speed clamps to +/-100000 ERPM -> +/-10000 = 0x2710 / 0xD8F0; a negative acceleration
    # is 0; a huge one saturates the int16 at 0x7FFF.
    f = protocol.make_position_velocity(SERVO, MOTOR, 0.0, 1e9, -5.0)
    assert f.data == h("00 00 00 00 27 10 00 00")
    f = protocol.make_position_velocity(SERVO, MOTOR, 0.0, -1e9, 1e300)
    assert f.data == h("00 00 00 00 D8 F0 7F FF")


def test_servo_decode_saturates_like_firmware() -> None:
    # int32 0x7FFFFFFF mA on the current packet is read as +60 A, not 2147483 A.
    got = protocol.decode_command(SERVO, CanFrame(0x168, h("7F FF FF FF"), True))
    assert isinstance(got, ServoCommand)
    assert got.value == 60.0
    # PV speed int16 0x7FFF = 327670 ERPM is above erpm_max: saturated at 100000.
    got = protocol.decode_command(SERVO, CanFrame(0x668, h("00 00 00 00 7F FF 80 00"), True))
    assert isinstance(got, ServoCommand)
    assert got.speed_erpm == 100000.0
    assert got.accel_erpm_s2 == 0.0  # negative acceleration reads as 0


# --- status frame (servo format) --------------------------------------------------------------

# position 90.0 deg = 900 * 0.1 -> int16 900 = 0x0384
# speed -1200 ERPM = -120 * 10 -> int16 -120 = 0xFF88
# current 2.50 A = 250 * 0.01 -> int16 250 = 0x00FA
# temperature 35 C -> int8 0x23; error 0
STATUS_A = h("03 84 FF 88 00 FA 23 00")
# position -123.4 deg -> -1234 = 0xFB2E; speed 32000 ERPM -> 3200 = 0x0C80;
# current -12.34 A -> -1234 = 0xFB2E; temperature -5 C -> 0xFB; error 2 (over-current)
STATUS_B = h("FB 2E 0C 80 FB 2E FB 02")


def _erpm_to_rad_s(profile: FirmwareProfile, erpm: float) -> float:
    # output rad/s = ERPM * 2 pi / (60 * pole_pairs * gear_ratio)
    return erpm * 2 * math.pi / (60 * profile.motor.pole_pairs * profile.motor.gear_ratio)


def test_status_reply_id() -> None:
    assert status_id(SERVO, MOTOR) == 0x2968
    assert SERVO.ids.reply_id(MOTOR) == 0x2968


@pytest.mark.parametrize(
    ("data", "deg", "erpm", "amps", "temp", "err"),
    [(STATUS_A, 90.0, -1200.0, 2.5, 35.0, 0), (STATUS_B, -123.4, 32000.0, -12.34, -5.0, 2)],
)
def test_status_decode(data: bytes, deg: float, erpm: float, amps: float, temp: float,
                       err: int) -> None:
    st = protocol.decode_status(SERVO, CanFrame(0x2968, data, True))
    assert st.motor_id == MOTOR
    assert st.position_rad == pytest.approx(math.radians(deg))
    # 1200 ERPM on AK60-6 (14 pole pairs, 6:1): 1200 * 2 pi / 5040 = 1.496 rad/s
    assert st.velocity_rad_s == pytest.approx(_erpm_to_rad_s(SERVO, erpm))
    assert st.current_a == pytest.approx(amps)
    assert st.temperature_c == temp
    assert st.error_code == err
    assert protocol.decode_reply(SERVO, CanFrame(0x2968, data, True)) == st


@pytest.mark.parametrize(
    ("data", "deg", "erpm", "amps", "temp", "err"),
    [(STATUS_A, 90.0, -1200.0, 2.5, 35.0, 0), (STATUS_B, -123.4, 32000.0, -12.34, -5.0, 2)],
)
def test_status_encode(data: bytes, deg: float, erpm: float, amps: float, temp: float,
                       err: int) -> None:
    status = MotorStatus(MOTOR, math.radians(deg), _erpm_to_rad_s(SERVO, erpm), amps, temp, err)
    f = protocol.encode_status(SERVO, status)
    assert f == CanFrame(0x2968, data, True)
    assert protocol.encode_reply(SERVO, status) == f


def test_status_on_mit_v3_is_servo_format() -> None:
    st = protocol.decode_reply(MIT_V3, CanFrame(0x2968, STATUS_A, True))
    assert st.position_rad == pytest.approx(math.pi / 2)
    assert st.current_a == pytest.approx(2.5)


def test_status_refuses_wrong_ids() -> None:
    for frame in (
        CanFrame(0x2968, STATUS_A, False),  # standard id
        CanFrame(0x2A68, STATUS_A, True),  # another packet type
        CanFrame(0x168, h("00 00 0F A0 00 00 00 00"), True),  # our own command echo
        CanFrame(0x2968, STATUS_A[:7], True),  # short
    ):
        with pytest.raises(ProtocolError):
            protocol.decode_reply(SERVO, frame)


def test_status_encode_clamps_to_int16() -> None:
    status = MotorStatus(MOTOR, 1e6, 1e9, 1e6, 1000.0, 0)
    assert protocol.encode_status(SERVO, status).data == h("7F FF 7F FF 7F FF 7F 00")
    status = MotorStatus(MOTOR, -1e6, -1e9, -1e6, -1000.0, 0)
    assert protocol.encode_status(SERVO, status).data == h("80 00 80 00 80 00 80 00")
