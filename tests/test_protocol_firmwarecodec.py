"""The plant firmware's bound codec (protocol/firmwarecodec.py) against the generic one:
the same command decoded, the same status frame, the same refusals."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance import protocol
from qdd_appliance.errors import DecodeError, EncodeError
from qdd_appliance.protocol import CanFrame, MotorStatus
from qdd_appliance.protocol.firmwarecodec import FirmwareCodec
from qdd_appliance.protocol.profiles import available_profiles, load_profile
from qdd_appliance.protocol.servo import ServoPacket, servo_id

PROFILES = [load_profile(n) for n in available_profiles()]
MOTOR_ID = 0x68
ODD = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**40, 2**40))


def _outcome(call: object, *args: object) -> object:
    try:
        return ("ok", call(*args))  # type: ignore[operator]
    except (EncodeError, DecodeError) as exc:
        return (type(exc), str(exc))


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
@settings(max_examples=150, deadline=None)
@given(data=st.binary(min_size=0, max_size=10), extended=st.booleans(),
       which=st.sampled_from(["current", "other", "huge"]), low=st.integers(0, 0xFFFF))
def test_the_bound_command_decoder_is_the_generic_one(profile: protocol.FirmwareProfile,
                                                      data: bytes, extended: bool, which: str,
                                                      low: int) -> None:
    current = (servo_id(profile, ServoPacket.CURRENT, MOTOR_ID) if profile.family == "servo"
               else profile.ids.command_base | MOTOR_ID)
    arb = {"current": current, "other": (current & ~0xFFFF) | low,
           "huge": 0x2000_0000 + low}[which]
    frame = CanFrame(arb, data, extended)
    got = _outcome(FirmwareCodec(profile, MOTOR_ID).command, frame)
    assert got == _outcome(protocol.decode_command, profile, frame)


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
@settings(max_examples=200, deadline=None)
@given(pos=st.one_of(st.floats(-1e4, 1e4), ODD), vel=st.one_of(st.floats(-1e3, 1e3), ODD),
       cur=st.one_of(st.floats(-80, 80), ODD), temp=st.one_of(st.floats(-300, 300), ODD),
       err=st.integers(-2, 300), other=st.booleans())
def test_the_bound_status_reply_is_the_generic_one(profile: protocol.FirmwareProfile,
                                                   pos: float, vel: float, cur: float,
                                                   temp: float, err: int, other: bool) -> None:
    status = MotorStatus(MOTOR_ID + other, pos, vel, cur, temp, err)
    got = _outcome(FirmwareCodec(profile, MOTOR_ID).reply, status)
    assert got == _outcome(protocol.encode_reply, profile, status)
