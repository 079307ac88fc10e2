"""Property tests (hypothesis) for the AK CAN codec's servo format.

Round trips: encode -> decode within one quantum, for every servo packet, set-origin and
the servo-format status frame; totality: the servo make_* encoders, fed any float (NaN, inf,
huge, subnormal), return a frame of at most 8 bytes whose values are clamped, or raise
EncodeError. The example budget (tests/fuzzhelp.py) is checked here.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance import protocol
from qdd_appliance.errors import EncodeError
from qdd_appliance.protocol import CanFrame, MotorStatus, ServoCommand, ServoPacket
from qdd_appliance.protocol.profiles import FirmwareProfile
from qdd_appliance.protocol.scaling import clamp

from .fuzzhelp import (
    BY_FAMILY,
    FAMILIES,
    FUZZ,
    MIT,
    N_CURRENT_CMD,
    N_DECODE,
    N_DECODE_BIG,
    N_ENCODE,
    N_RT_MIT,
    N_RT_MIT_REPLY,
    _close,
    _is_finite,
    any_floats,
    motor_ids,
)

SERVO = BY_FAMILY["servo"]
STATUS_PROFILES = BY_FAMILY["servo"] + BY_FAMILY["mit-v3"]  # servo-format feedback
N_RT_SERVO = 800
N_RT_STATUS = 400


def test_example_budget() -> None:
    total = (len(FAMILIES) * N_DECODE + N_DECODE_BIG + 2 * N_ENCODE + N_CURRENT_CMD
             + N_RT_SERVO + len(MIT) * N_RT_MIT + N_RT_STATUS + N_RT_MIT_REPLY)
    assert total >= 10_000
    for family in FAMILIES:
        assert BY_FAMILY[family], f"no shipped profile of family {family}"


# --- round trips -------------------------------------------------------------------------


@st.composite
def servo_case(draw: st.DrawFn) -> tuple[FirmwareProfile, ServoPacket, int, tuple[float, ...]]:
    """A profile, a packet type and in-range engineering values for it."""
    prof = draw(st.sampled_from(SERVO))
    s = prof.servo
    assert s is not None
    packet = draw(st.sampled_from([p for p in ServoPacket if p is not ServoPacket.SET_ORIGIN]))
    mid = draw(motor_ids)

    def rng(lo: float, hi: float) -> float:
        return draw(st.floats(lo, hi, allow_nan=False, allow_infinity=False))

    if packet is ServoPacket.DUTY:
        vals: tuple[float, ...] = (rng(-s.duty_max, s.duty_max),)
    elif packet is ServoPacket.CURRENT:
        vals = (rng(-s.current_max_a, s.current_max_a),)
    elif packet is ServoPacket.CURRENT_BRAKE:
        vals = (rng(0.0, s.brake_current_max_a),)
    elif packet is ServoPacket.RPM:
        vals = (rng(-s.erpm_max, s.erpm_max),)
    elif packet is ServoPacket.POSITION:
        vals = (rng(-s.position_max_deg, s.position_max_deg),)
    else:
        speed_top = min(s.erpm_max, 32767 * s.pv_speed_lsb_erpm)
        vals = (rng(-s.position_max_deg, s.position_max_deg), rng(-speed_top, speed_top),
                rng(0.0, 32767 * s.pv_accel_lsb_erpm_s2))
    return prof, packet, mid, vals


def _make_servo(prof: FirmwareProfile, packet: ServoPacket, mid: int,
                vals: tuple[float, ...]) -> CanFrame:
    return SERVO_MAKERS[packet](prof, mid, *vals)  # defined with the encoder fuzz below


def _servo_quantum(prof: FirmwareProfile, packet: ServoPacket) -> float:
    s = prof.servo
    assert s is not None
    return {
        ServoPacket.DUTY: 1 / s.duty_scale,
        ServoPacket.CURRENT: 1 / s.current_scale,
        ServoPacket.CURRENT_BRAKE: 1 / s.current_scale,
        ServoPacket.RPM: 1.0,
        ServoPacket.POSITION: 1 / s.position_scale,
        ServoPacket.POSITION_VELOCITY: 1 / s.position_scale,
    }[packet]


@settings(FUZZ, max_examples=N_RT_SERVO)
@given(servo_case())
def test_servo_round_trip(case: tuple[FirmwareProfile, ServoPacket, int, tuple[float, ...]]
                          ) -> None:
    prof, packet, mid, vals = case
    s = prof.servo
    assert s is not None
    frame = _make_servo(prof, packet, mid, vals)
    assert frame.is_extended
    assert frame.arbitration_id == prof.ids.command_base | (int(packet) << 8) | mid
    got = protocol.decode_command(prof, frame)
    assert isinstance(got, ServoCommand)
    assert got.packet is packet
    assert got.motor_id == mid
    assert _close(got.value, vals[0], _servo_quantum(prof, packet))
    if packet is ServoPacket.POSITION_VELOCITY:
        assert _close(got.speed_erpm, vals[1], s.pv_speed_lsb_erpm)
        assert _close(got.accel_erpm_s2, vals[2], s.pv_accel_lsb_erpm_s2)


@pytest.mark.parametrize("prof", SERVO, ids=lambda p: p.name)
def test_set_origin_round_trip(prof: FirmwareProfile) -> None:
    assert prof.servo is not None
    for mode in prof.servo.origin_modes:
        for mid in (0, 1, 0x68, 255):
            got = protocol.decode_command(prof, protocol.make_set_origin(prof, mid, mode))
            assert got == ServoCommand(ServoPacket.SET_ORIGIN, mid, float(mode))


@st.composite
def status_case(draw: st.DrawFn) -> tuple[FirmwareProfile, MotorStatus]:
    prof = draw(st.sampled_from(STATUS_PROFILES))
    st_ = prof.status
    pos_deg = draw(st.floats(-3200.0, 3200.0))
    erpm = draw(st.floats(-320000.0, 320000.0))
    amps = draw(st.floats(-60.0, 60.0))
    temp = draw(st.floats(-20.0, 127.0))
    err = draw(st.integers(0, 255))
    assert 32767 * st_.position_deg_per_lsb >= 3200
    return prof, MotorStatus(draw(motor_ids), math.radians(pos_deg),
                             prof.motor.erpm_to_output_rad_s(erpm), amps, temp, err)


@settings(FUZZ, max_examples=N_RT_STATUS)
@given(status_case())
def test_status_round_trip(case: tuple[FirmwareProfile, MotorStatus]) -> None:
    prof, status = case
    frame = protocol.encode_status(prof, status)
    assert frame == protocol.encode_reply(prof, status)
    assert len(frame.data) == 8
    assert frame.arbitration_id == prof.ids.reply_id(status.motor_id)
    got = protocol.decode_status(prof, frame)
    assert got == protocol.decode_reply(prof, frame)
    sc = prof.status
    assert got.motor_id == status.motor_id
    assert _close(got.position_rad, status.position_rad, math.radians(sc.position_deg_per_lsb))
    assert _close(got.velocity_rad_s, status.velocity_rad_s,
                  prof.motor.erpm_to_output_rad_s(sc.speed_erpm_per_lsb))
    assert _close(got.current_a, status.current_a, sc.current_a_per_lsb)
    assert _close(got.temperature_c, status.temperature_c, 1.0)
    assert got.error_code == status.error_code


# --- encoder fuzz ------------------------------------------------------------------------

SERVO_MAKERS: dict[ServoPacket, Callable[..., CanFrame]] = {
    ServoPacket.DUTY: protocol.make_duty,
    ServoPacket.CURRENT: protocol.make_current,
    ServoPacket.CURRENT_BRAKE: protocol.make_current_brake,
    ServoPacket.RPM: protocol.make_rpm,
    ServoPacket.POSITION: protocol.make_position,
    ServoPacket.POSITION_VELOCITY: protocol.make_position_velocity,
}


@settings(FUZZ, max_examples=N_ENCODE)
@given(prof=st.sampled_from(SERVO),
       packet=st.sampled_from(list(SERVO_MAKERS)),
       mid=motor_ids,
       a=any_floats, b=any_floats, c=any_floats)
def test_servo_encoders_fuzz(prof: FirmwareProfile, packet: ServoPacket, mid: int,
                             a: float, b: float, c: float) -> None:
    s = prof.servo
    assert s is not None
    args = (a, b, c) if packet is ServoPacket.POSITION_VELOCITY else (a,)
    try:
        frame = SERVO_MAKERS[packet](prof, mid, *args)
    except EncodeError:
        assert not all(_is_finite(x) for x in args), f"finite {args} refused"
        return
    assert all(_is_finite(x) for x in args), f"non-finite {args} accepted"
    assert isinstance(frame, CanFrame)
    assert len(frame.data) <= 8
    got = protocol.decode_command(prof, frame)
    assert isinstance(got, ServoCommand)
    lo, hi = {
        ServoPacket.DUTY: (-s.duty_max, s.duty_max),
        ServoPacket.CURRENT: (-s.current_max_a, s.current_max_a),
        ServoPacket.CURRENT_BRAKE: (0.0, s.brake_current_max_a),
        ServoPacket.RPM: (-s.erpm_max, s.erpm_max),
        ServoPacket.POSITION: (-s.position_max_deg, s.position_max_deg),
        ServoPacket.POSITION_VELOCITY: (-s.position_max_deg, s.position_max_deg),
    }[packet]
    # the frame carries the clamped value, never a wrapped one
    assert _close(got.value, clamp(float(a), lo, hi), _servo_quantum(prof, packet))
    if packet is ServoPacket.POSITION_VELOCITY:
        (n,) = struct.unpack(">i", frame.data[:4])
        assert abs(n) <= s.position_max_deg * s.position_scale
        speed_top = min(s.erpm_max, 32767 * s.pv_speed_lsb_erpm)
        assert _close(got.speed_erpm, clamp(float(b), -speed_top, speed_top),
                      s.pv_speed_lsb_erpm)
        assert _close(got.accel_erpm_s2, clamp(float(c), 0.0, 32767 * s.pv_accel_lsb_erpm_s2),
                      s.pv_accel_lsb_erpm_s2)
