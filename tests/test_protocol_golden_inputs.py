"""Golden-byte tests of the encoders' inputs: non-finite values, bad motor ids, mode
mismatches, and make_zero_current / make_current_command.

Expected bytes by hand from the notes, not by the codec (see tests/goldenhelp.py).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import pytest

from qdd_appliance import protocol
from qdd_appliance.errors import EncodeError
from qdd_appliance.protocol import CanFrame, MitCommand, MitSpecial, MotorStatus, ServoCommand
from qdd_appliance.protocol.profiles import FirmwareProfile, load_profile

from .goldenhelp import MIT_V1, MIT_V3, MOTOR, SERVO, SERVO_PROFILES, h

MIT_PROFILES = [MIT_V1, load_profile("ak80-9-mit-v1"), MIT_V3]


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
