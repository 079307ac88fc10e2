"""Golden-byte tests: every example frame in the protocol notes, plus hand-computed frames.

Reference: /work/shared/reference/cubemars-ak-protocol.md. Every expected byte string below
was written down by hand from the notes (the arithmetic is in the comments), not produced
by the codec under test.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import sys
from typing import Any

import pytest

from qdd_appliance import protocol
from qdd_appliance.errors import EncodeError, ProtocolError
from qdd_appliance.protocol import (
    CanFrame,
    MitCommand,
    MitSpecial,
    MotorStatus,
    ServoCommand,
    ServoPacket,
)
from qdd_appliance.protocol.profiles import FirmwareProfile, load_profile
from qdd_appliance.protocol.servo import status_id

MOTOR = 0x68  # AKA60-6 V3.2 default controller id (104)

SERVO = load_profile("ak60-6-servo")
MIT_V1 = load_profile("ak60-6-mit-v1")
MIT_V3 = load_profile("ak60-6-mit-v3")
SERVO_PROFILES = [load_profile("ak60-6-servo"), load_profile("ak60-6-servo-periodic"),
                  load_profile("ak80-9-servo")]
MIT_PROFILES = [MIT_V1, load_profile("ak80-9-mit-v1"), MIT_V3]


def h(text: str) -> bytes:
    return bytes.fromhex(text)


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


# --- MIT V1 special frames --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("which", "last"), [(MitSpecial.ENTER, 0xFC), (MitSpecial.EXIT, 0xFD),
                        (MitSpecial.SET_ZERO, 0xFE)],
)
def test_mit_v1_special_frames(which: MitSpecial, last: int) -> None:
    f = protocol.make_special(MIT_V1, MOTOR, which)
    assert f == CanFrame(MOTOR, b"\xff" * 7 + bytes([last]), False)
    assert f.data == h("FF FF FF FF FF FF FF") + bytes([last])
    assert protocol.decode_command(MIT_V1, f) is which


def test_mit_v1_special_frame_other_motor_id() -> None:
    assert protocol.make_special(MIT_V1, 1, MitSpecial.ENTER).arbitration_id == 0x001


@pytest.mark.parametrize("which", list(MitSpecial))
@pytest.mark.parametrize("profile", [MIT_V3, *SERVO_PROFILES], ids=lambda p: p.name)
def test_special_frames_refused_off_mit_v1(profile: FirmwareProfile, which: MitSpecial) -> None:
    with pytest.raises(EncodeError):
        protocol.make_special(profile, MOTOR, which)


# --- MIT V1 command frames, hand-computed -----------------------------------------------------
# float_to_uint(x, lo, hi, bits) = trunc((clamp(x) - lo) * (2^bits - 1) / (hi - lo))
# ak60-6-mit-v1: P +/-12.5 (16 bit), V +/-45, Kp 0..500, Kd 0..5, T +/-15 (12 bit)
# Layout: D0 p[15:8] D1 p[7:0] D2 v[11:4] D3 v[3:0]<<4|kp[11:8] D4 kp[7:0]
#         D5 kd[11:4] D6 kd[3:0]<<4|t[11:8] D7 t[7:0]


def test_mit_v1_all_zero() -> None:
    # p  = trunc(12.5 * 65535 / 25)  = trunc(32767.5) = 32767 = 0x7FFF
    # v  = trunc(45 * 4095 / 90)     = trunc(2047.5)  = 2047  = 0x7FF
    # kp = kd = 0;  t = trunc(15 * 4095 / 30) = 2047 = 0x7FF
    # D = 7F FF | 7F | F0 (0xF<<4 | 0x0) | 00 | 00 | 07 (0x0<<4 | 0x7) | FF
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 0.0))
    assert f == CanFrame(MOTOR, h("7F FF 7F F0 00 00 07 FF"), False)


def test_mit_v1_nontrivial() -> None:
    # p = 1.0:    trunc(13.5 * 65535 / 25)  = trunc(35388.9)  = 35388 = 0x8A3C
    #             (rounding would give 35389: this checks truncation)
    # v = 10.0:   trunc(55 * 4095 / 90)     = trunc(2502.5)   = 2502  = 0x9C6
    # kp = 100:   trunc(100 * 4095 / 500)   = 819             = 0x333
    # kd = 1.0:   trunc(1 * 4095 / 5)       = 819             = 0x333
    # t = -2.5:   trunc(12.5 * 4095 / 30)   = trunc(1706.25)  = 1706  = 0x6AA
    # D0 8A D1 3C D2 9C D3 (6<<4)|3 = 63 D4 33 D5 33 D6 (3<<4)|6 = 36 D7 AA
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(1.0, 10.0, 100.0, 1.0, -2.5))
    assert f == CanFrame(MOTOR, h("8A 3C 9C 63 33 33 36 AA"), False)


def test_mit_v1_nontrivial_decodes_back() -> None:
    got = protocol.decode_command(MIT_V1, CanFrame(MOTOR, h("8A 3C 9C 63 33 33 36 AA"), False))
    assert isinstance(got, MitCommand)
    # uint_to_float(n) = n * (hi - lo) / (2^bits - 1) + lo
    assert got.position_rad == pytest.approx(35388 * 25 / 65535 - 12.5)
    assert got.velocity_rad_s == pytest.approx(2502 * 90 / 4095 - 45)
    assert got.kp == pytest.approx(819 * 500 / 4095)
    assert got.kd == pytest.approx(819 * 5 / 4095)
    assert got.torque_nm == pytest.approx(1706 * 30 / 4095 - 15)


def test_mit_v1_ak80_9_ranges() -> None:
    # ak80-9-mit-v1: V +/-50, T +/-18.  v = 25: trunc(75 * 4095 / 100) = trunc(3071.25) = 3071
    # = 0xBFF; t = 9: trunc(27 * 4095 / 36) = trunc(3071.25) = 0xBFF; p = 0 -> 0x7FFF;
    # kp = 500 -> 0xFFF, kd = 5 -> 0xFFF.
    # D0 7F D1 FF D2 BF D3 (F<<4)|F = FF D4 FF D5 FF D6 (F<<4)|B = FB D7 FF
    prof = load_profile("ak80-9-mit-v1")
    f = protocol.make_mit(prof, 1, MitCommand(0.0, 25.0, 500.0, 5.0, 9.0))
    assert f == CanFrame(0x001, h("7F FF BF FF FF FF FB FF"), False)


def test_mit_torque_clamps() -> None:
    # beyond t_max packs to 0xFFF, below t_min to 0 (never wrapped)
    hi = protocol.make_mit(MIT_V1, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 100.0))
    lo = protocol.make_mit(MIT_V1, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, -100.0))
    assert ((hi.data[6] & 0xF) << 8) | hi.data[7] == 0xFFF
    assert ((lo.data[6] & 0xF) << 8) | lo.data[7] == 0
    assert hi.data == h("7F FF 7F F0 00 00 0F FF")
    assert lo.data == h("7F FF 7F F0 00 00 00 00")
    # the V3 layout puts T in the same place
    hi3 = protocol.make_mit(MIT_V3, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 1e9))
    lo3 = protocol.make_mit(MIT_V3, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, -1e9))
    assert ((hi3.data[6] & 0xF) << 8) | hi3.data[7] == 0xFFF
    assert ((lo3.data[6] & 0xF) << 8) | lo3.data[7] == 0


def test_mit_all_fields_clamp() -> None:
    # everything above max: p 0xFFFF, v kp kd t 0xFFF; everything below min: all 0
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(99.0, 999.0, 1e4, 99.0, 99.0))
    assert f.data == h("FF FF FF FF FF FF FF FF")
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(-99.0, -999.0, -1.0, -1.0, -99.0))
    assert f.data == h("00 00 00 00 00 00 00 00")


# --- MIT V3 command frame, hand-computed ------------------------------------------------------


def test_mit_v3_nontrivial() -> None:
    # ak60-6-mit-v3: P +/-12.56, V +/-60, Kp 0..500, Kd 0..5, T +/-12; id (8 << 8) | 0x68
    # kp = 50:    trunc(50 * 4095 / 500)          = trunc(409.5)     = 409   = 0x199
    # kd = 0.5:   trunc(0.5 * 4095 / 5)           = trunc(409.5)     = 409   = 0x199
    # p = -3.14:  trunc(9.42 * 65535 / 25.12)     = trunc(24575.625) = 24575 = 0x5FFF
    # v = 20:     trunc(80 * 4095 / 120)          = 2730             = 0xAAA
    # t = 6:      trunc(18 * 4095 / 24)           = trunc(3071.25)   = 3071  = 0xBFF
    # Layout Kp Kd P V T:
    # D0 kp[11:4]=19 D1 kp[3:0]<<4|kd[11:8] = 91 D2 kd[7:0] = 99 D3 5F D4 FF
    # D5 v[11:4] = AA D6 v[3:0]<<4|t[11:8] = AB D7 t[7:0] = FF
    f = protocol.make_mit(MIT_V3, MOTOR, MitCommand(-3.14, 20.0, 50.0, 0.5, 6.0))
    assert f == CanFrame(0x868, h("19 91 99 5F FF AA AB FF"), True)
    got = protocol.decode_command(MIT_V3, f)
    assert isinstance(got, MitCommand)
    assert got.kp == pytest.approx(409 * 500 / 4095)
    assert got.kd == pytest.approx(409 * 5 / 4095)
    assert got.position_rad == pytest.approx(24575 * 25.12 / 65535 - 12.56)
    assert got.velocity_rad_s == pytest.approx(2730 * 120 / 4095 - 60)
    assert got.torque_nm == pytest.approx(3071 * 24 / 4095 - 12)


def test_mit_v3_all_zero() -> None:
    # kp = kd = 0; p = trunc(12.56 * 65535 / 25.12) = trunc(32767.5) = 0x7FFF;
    # v = trunc(60 * 4095 / 120) = 2047 = 0x7FF; t = trunc(12 * 4095 / 24) = 0x7FF
    # D = 00 | 00 | 00 | 7F FF | 7F | F7 (0xF<<4 | 0x7) | FF
    f = protocol.make_mit(MIT_V3, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 0.0))
    assert f == CanFrame(0x868, h("00 00 00 7F FF 7F F7 FF"), True)


def test_mit_v3_decode_refuses_standard_id() -> None:
    with pytest.raises(ProtocolError):
        protocol.decode_command(MIT_V3, CanFrame(0x068, h("00 00 00 7F FF 7F F7 FF"), False))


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


# --- MIT V1 reply -----------------------------------------------------------------------------


def test_mit_v1_reply_decode() -> None:
    # D0 driver id 0x01; p = 0x8A3C = 35388; v = 0x9C6 = 2502; effort i = 0x6AA = 1706;
    # D6 temperature 40 (raw); D7 error 0.
    # D3 = v[11:4] = 9C, D4 = v[3:0]<<4 | i[11:8] = 66, D5 = i[7:0] = AA
    st = protocol.decode_reply(MIT_V1, CanFrame(0x000, h("01 8A 3C 9C 66 AA 28 00"), False))
    assert st.motor_id == 1
    assert st.position_rad == pytest.approx(35388 * 25 / 65535 - 12.5)
    assert st.velocity_rad_s == pytest.approx(2502 * 90 / 4095 - 45)
    # reply_effort = "torque" over [-15, 15]: torque 1706 * 30 / 4095 - 15 = -2.5018 Nm,
    # current = torque / (K_t * gear) = torque / (0.078 * 6)
    torque = 1706 * 30 / 4095 - 15
    assert st.current_a == pytest.approx(torque / (0.078 * 6))
    assert st.temperature_c == 40.0
    assert st.error_code == 0


def test_mit_v1_reply_six_bytes() -> None:
    st = protocol.decode_reply(MIT_V1, CanFrame(0x000, h("01 7F FF 7F F7 FF"), False))
    assert st.position_rad == pytest.approx(32767 * 25 / 65535 - 12.5)
    assert st.velocity_rad_s == pytest.approx(2047 * 90 / 4095 - 45)
    assert st.current_a == pytest.approx((2047 * 30 / 4095 - 15) / 0.468)
    assert math.isnan(st.temperature_c)
    assert st.error_code == 0


def test_mit_v1_reply_encode() -> None:
    torque = 1706 * 30 / 4095 - 15
    status = MotorStatus(1, 35388 * 25 / 65535 - 12.5, 2502 * 90 / 4095 - 45,
                         torque / 0.468, 40.0, 0)
    f = protocol.encode_reply(MIT_V1, status)
    assert not f.is_extended
    assert f.arbitration_id == 0x000
    # the codes are exact (uint_to_float of a code); truncation may land one below
    p = (f.data[1] << 8) | f.data[2]
    v = (f.data[3] << 4) | (f.data[4] >> 4)
    i = ((f.data[4] & 0xF) << 8) | f.data[5]
    assert f.data[0] == 1
    assert p in (35387, 35388)
    assert v in (2501, 2502)
    assert i in (1705, 1706)
    assert f.data[6:] == h("28 00")


def test_mit_v1_reply_refuses_extended() -> None:
    with pytest.raises(ProtocolError):
        protocol.decode_reply(MIT_V1, CanFrame(0x000, h("01 8A 3C 9C 66 AA 28 00"), True))


# --- non-finite values and bad motor ids ------------------------------------------------------

BAD_FLOATS = [math.nan, math.inf, -math.inf]

def call_maker(kind: str, prof: FirmwareProfile, motor_id: Any, *args: Any) -> CanFrame:
    """Call one encoder by kind; missing numeric arguments are 0 (temperature 20 C)."""
    a = [*args, *([0.0] * (5 - len(args)))]
    match kind:
        case "duty":
            return protocol.make_duty(prof, motor_id, a[0])
        case "current":
            return protocol.make_current(prof, motor_id, a[0])
        case "brake":
            return protocol.make_current_brake(prof, motor_id, a[0])
        case "rpm":
            return protocol.make_rpm(prof, motor_id, a[0])
        case "position":
            return protocol.make_position(prof, motor_id, a[0])
        case "pv":
            return protocol.make_position_velocity(prof, motor_id, a[0], a[1], a[2])
        case "origin":
            return protocol.make_set_origin(prof, motor_id, 0)
        case "current_command":
            return protocol.make_current_command(prof, motor_id, a[0])
        case "zero":
            return protocol.make_zero_current(prof, motor_id)
        case "mit":
            return protocol.make_mit(prof, motor_id, MitCommand(a[0], a[1], a[2], a[3], a[4]))
        case "reply":
            temp = a[3] if len(args) > 3 else 20.0
            return protocol.encode_reply(prof, MotorStatus(motor_id, a[0], a[1], a[2], temp, 0))
        case _:
            return protocol.make_special(prof, motor_id, MitSpecial[kind.removeprefix("special-")])


# kind -> how many float arguments it takes
SERVO_FLOAT_KINDS = {"duty": 1, "current": 1, "brake": 1, "rpm": 1, "position": 1, "pv": 3,
                     "current_command": 1}
MIT_FLOAT_KINDS = {"mit": 5, "current_command": 1}
FLOAT_MAKERS: list[tuple[str, FirmwareProfile, int]] = [
    (kind, prof, n) for prof in SERVO_PROFILES for kind, n in SERVO_FLOAT_KINDS.items()
] + [(kind, prof, n) for prof in MIT_PROFILES for kind, n in MIT_FLOAT_KINDS.items()]
NONFINITE_CASES = [
    pytest.param(kind, prof, i, bad, id=f"{kind}-{prof.name}-arg{i}-{bad}")
    for kind, prof, nargs in FLOAT_MAKERS
    for i in range(nargs)
    for bad in BAD_FLOATS
]


@pytest.mark.parametrize(("kind", "prof", "index", "bad"), NONFINITE_CASES)
def test_nonfinite_refused(kind: str, prof: FirmwareProfile, index: int, bad: float) -> None:
    args = [0.0] * 5
    args[index] = bad
    with pytest.raises(EncodeError):
        call_maker(kind, prof, MOTOR, *args)


@pytest.mark.parametrize("bad", BAD_FLOATS)
def test_set_origin_nonfinite_refused(bad: float) -> None:
    with pytest.raises(EncodeError):
        protocol.make_set_origin(SERVO, MOTOR, bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", BAD_FLOATS)
@pytest.mark.parametrize("field", range(4))
@pytest.mark.parametrize("prof", [SERVO, MIT_V1, MIT_V3], ids=lambda p: p.name)
def test_encode_reply_nonfinite_refused(prof: FirmwareProfile, field: int, bad: float) -> None:
    # position, velocity, current, temperature of a status; both reply formats
    values = [0.0, 0.0, 0.0, 20.0]
    values[field] = bad
    with pytest.raises(EncodeError):
        call_maker("reply", prof, 1, *values)


@pytest.mark.parametrize("bad", ["1.0", None, [1.0], 1j])
def test_non_numbers_refused(bad: object) -> None:
    for kind, prof, nargs in FLOAT_MAKERS:
        for i in range(nargs):
            args: list[object] = [0.0] * 5
            args[i] = bad
            with pytest.raises(EncodeError):
                call_maker(kind, prof, MOTOR, *args)


def test_int_beyond_float_range_refused() -> None:
    with pytest.raises(EncodeError):
        protocol.make_current(SERVO, MOTOR, 10**400)
    with pytest.raises(EncodeError):
        protocol.make_mit(MIT_V1, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 10**400))


# every encoder that takes a motor id
ID_KINDS = [
    *[(kind, prof) for prof in SERVO_PROFILES
      for kind in (*SERVO_FLOAT_KINDS, "origin", "zero", "reply")],
    *[(kind, prof) for prof in MIT_PROFILES for kind in (*MIT_FLOAT_KINDS, "zero", "reply")],
    *[(f"special-{w.name}", MIT_V1) for w in MitSpecial],
]
ID_IDS = [f"{kind}-{prof.name}" for kind, prof in ID_KINDS]


@pytest.mark.parametrize("motor_id", [256, -1, 0x7FF, True, 1.0, "1"])
@pytest.mark.parametrize(("kind", "prof"), ID_KINDS, ids=ID_IDS)
def test_bad_motor_id_refused(kind: str, prof: FirmwareProfile, motor_id: object) -> None:
    with pytest.raises(EncodeError):
        call_maker(kind, prof, motor_id)


@pytest.mark.parametrize("motor_id", [0, 1, MOTOR, 255])
@pytest.mark.parametrize(("kind", "prof"), ID_KINDS, ids=ID_IDS)
def test_good_motor_id_accepted(kind: str, prof: FirmwareProfile, motor_id: int) -> None:
    f = call_maker(kind, prof, motor_id)
    assert len(f.data) <= 8
    if kind == "reply" and prof.family == "mit-v1":
        assert f.data[0] == motor_id  # V1 reply: D0 carries the driver id
    else:
        assert f.arbitration_id & 0xFF == motor_id


def test_mode_mismatch_refused() -> None:
    with pytest.raises(EncodeError):
        protocol.make_mit(SERVO, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(EncodeError):
        protocol.make_current(MIT_V1, MOTOR, 1.0)
    with pytest.raises(EncodeError):
        protocol.make_duty(MIT_V3, MOTOR, 0.1)


# --- make_zero_current / make_current_command -------------------------------------------------


@pytest.mark.parametrize("profile", SERVO_PROFILES, ids=lambda p: p.name)
def test_zero_current_servo(profile: FirmwareProfile) -> None:
    assert protocol.make_zero_current(profile, MOTOR) == CanFrame(0x168, h("00 00 00 00"), True)


def test_zero_current_mit_v1() -> None:
    # zero torque, zero gains: same as the all-zero command
    assert protocol.make_zero_current(MIT_V1, MOTOR) == CanFrame(
        MOTOR, h("7F FF 7F F0 00 00 07 FF"), False)


def test_zero_current_mit_v3() -> None:
    assert protocol.make_zero_current(MIT_V3, MOTOR) == CanFrame(
        0x868, h("00 00 00 7F FF 7F F7 FF"), True)


@pytest.mark.parametrize("profile", SERVO_PROFILES, ids=lambda p: p.name)
def test_current_command_servo(profile: FirmwareProfile) -> None:
    assert protocol.make_current_command(profile, MOTOR, 4.0) == CanFrame(
        0x168, h("00 00 0F A0"), True)
    assert protocol.make_current_command(profile, MOTOR, -100.0).data == h("FF FF 15 A0")


def test_current_command_mit_v1() -> None:
    # 2 A * (0.078 Nm/A * 6) = 0.936 Nm output torque; gains and P/V zero.
    # t = trunc((0.936 + 15) * 4095 / 30) = trunc(2175.264) = 2175 = 0x87F
    # D6 = (kd[3:0]=0)<<4 | 0x8 = 08, D7 = 7F
    f = protocol.make_current_command(MIT_V1, MOTOR, 2.0)
    assert f == CanFrame(MOTOR, h("7F FF 7F F0 00 00 08 7F"), False)
    got = protocol.decode_command(MIT_V1, f)
    assert isinstance(got, MitCommand)
    assert got.kp == 0.0
    assert got.kd == 0.0
    assert got.torque_nm == pytest.approx(0.936, abs=30 / 4095)


def test_current_command_mit_v3() -> None:
    # 2 A -> 0.936 Nm; t = trunc((0.936 + 12) * 4095 / 24) = trunc(2207.22) = 2207 = 0x89F
    # D6 = v[3:0]<<4 | t[11:8] = F8, D7 = 9F
    f = protocol.make_current_command(MIT_V3, MOTOR, 2.0)
    assert f == CanFrame(0x868, h("00 00 00 7F FF 7F F8 9F"), True)


def test_current_command_mit_saturates_torque() -> None:
    # 100 A would be 46.8 Nm: clamps at t_max (0xFFF), never wraps
    f = protocol.make_current_command(MIT_V1, MOTOR, 100.0)
    assert f.data[6:] == h("0F FF")
    f = protocol.make_current_command(MIT_V1, MOTOR, -1e308)
    assert f.data[6:] == h("00 00")
    ak80 = load_profile("ak80-9-mit-v1")  # 0.115 * 9 > 1: float max * k overflows to inf
    f = protocol.make_current_command(ak80, 1, sys.float_info.max)
    assert f.data[6:] == h("0F FF")


@pytest.mark.parametrize("torque", [14.979, 14.987, 14.995])
def test_mit_v1_command_never_aliases_special_frame(torque: float) -> None:
    # P, V, Kp, Kd at their maxima pack to FF FF | FF | F.. and the torque code 0xFFC-0xFFE
    # (trunc((14.995 + 15) * 4095 / 30) = trunc(4094.3) = 0xFFE) would make the bytes
    # FF x7 FE = SET ZERO. The encoder lowers Kd by one code (0xFFE): D6 = EF.
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(12.5, 45.0, 500.0, 5.0, torque))
    assert f.data[:6] == h("FF FF FF FF FF FF")
    assert f.data[6] == 0xEF
    got = protocol.decode_command(MIT_V1, f)
    assert isinstance(got, MitCommand)
    assert got.kd == pytest.approx(5.0, abs=5 / 4095 * (1 + 1e-9))
    assert got.torque_nm == pytest.approx(torque, abs=30 / 4095)


def test_position_velocity_fine_accel_lsb_saturates() -> None:
    # A profile with pv_accel_lsb_erpm_s2 < 1 scales by > 1: a huge finite acceleration
    # must saturate at int16 0x7FFF, not overflow to round(inf) (OverflowError).
    assert SERVO.servo is not None
    fine = dataclasses.replace(SERVO, servo=dataclasses.replace(SERVO.servo,
                                                                pv_accel_lsb_erpm_s2=0.5))
    f = protocol.make_position_velocity(fine, MOTOR, 0.0, 0.0, sys.float_info.max)
    assert f.data[6:] == h("7F FF")
    got = protocol.decode_command(fine, f)
    assert isinstance(got, ServoCommand)
    assert got.accel_erpm_s2 == 32767 * 0.5
