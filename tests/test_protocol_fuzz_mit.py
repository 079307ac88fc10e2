"""Property tests (hypothesis) for the AK CAN codec's MIT format and the current command.

Round trips: encode -> decode within one quantum, for MIT commands on every MIT profile
and for the MIT V1 reply; totality: make_mit and make_current_command / make_zero_current,
fed any float, return a frame of at most 8 bytes whose values are clamped, or raise
EncodeError.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance import protocol
from qdd_appliance.errors import EncodeError
from qdd_appliance.protocol import MitCommand, MitSpecial, MotorStatus, ServoCommand, ServoPacket
from qdd_appliance.protocol.profiles import FirmwareProfile
from qdd_appliance.protocol.scaling import clamp, quantum

from .fuzzhelp import (
    BY_FAMILY,
    EPS,
    FUZZ,
    MIT,
    N_CURRENT_CMD,
    N_ENCODE,
    N_RT_MIT,
    N_RT_MIT_REPLY,
    PROFILES,
    _as_tuple,
    _close,
    _is_finite,
    _mit_fields,
    any_floats,
    motor_ids,
)

MIT_V1 = BY_FAMILY["mit-v1"]


def _mit_values(prof: FirmwareProfile) -> st.SearchStrategy[tuple[float, ...]]:
    return st.tuples(*(st.floats(lo, hi, allow_nan=False, allow_infinity=False)
                       for lo, hi, _ in _mit_fields(prof)))


@pytest.mark.parametrize("prof", MIT, ids=lambda p: p.name)
def test_mit_round_trip(prof: FirmwareProfile) -> None:
    @settings(FUZZ, max_examples=N_RT_MIT)
    @given(mid=motor_ids, vals=_mit_values(prof))
    def check(mid: int, vals: tuple[float, float, float, float, float]) -> None:
        frame = protocol.make_mit(prof, mid, MitCommand(*vals))
        assert len(frame.data) == 8
        assert frame.is_extended == (prof.family == "mit-v3")
        assert frame.arbitration_id == prof.ids.command_base | mid
        got = protocol.decode_command(prof, frame)
        if isinstance(got, MitSpecial):
            # an all-max command on V1 is FF x8 and can never collide with FC/FD/FE
            pytest.fail(f"command decoded as special frame: {frame}")
        assert isinstance(got, MitCommand)
        for g, v, (lo, hi, bits) in zip(_as_tuple(got), vals, _mit_fields(prof), strict=True):
            q = quantum(lo, hi, bits)
            assert _close(g, v, q), (g, v, q)
            assert lo - EPS <= g <= hi + EPS

    check()


@st.composite
def mit_reply_case(draw: st.DrawFn) -> tuple[FirmwareProfile, MotorStatus]:
    prof = draw(st.sampled_from(MIT_V1))
    m = prof.mit
    assert m is not None
    k = 1.0 if m.reply_effort == "current" else prof.motor.output_torque_per_amp
    temp_hi = {"raw": 255.0, "minus40": 215.0, "scaled100": 100.0}[m.temperature]
    temp_lo = -40.0 if m.temperature == "minus40" else 0.0
    return prof, MotorStatus(
        draw(motor_ids),
        draw(st.floats(m.p_min, m.p_max)),
        draw(st.floats(m.v_min, m.v_max)),
        draw(st.floats(m.reply_effort_min / k, m.reply_effort_max / k)),
        draw(st.floats(temp_lo, temp_hi)),
        draw(st.integers(0, 255)),
    )


@settings(FUZZ, max_examples=N_RT_MIT_REPLY)
@given(mit_reply_case())
def test_mit_v1_reply_round_trip(case: tuple[FirmwareProfile, MotorStatus]) -> None:
    prof, status = case
    m = prof.mit
    assert m is not None
    frame = protocol.encode_reply(prof, status)
    assert not frame.is_extended
    assert len(frame.data) == 8
    got = protocol.decode_reply(prof, frame)
    k = 1.0 if m.reply_effort == "current" else prof.motor.output_torque_per_amp
    assert got.motor_id == status.motor_id
    assert _close(got.position_rad, status.position_rad, quantum(m.p_min, m.p_max, m.p_bits))
    assert _close(got.velocity_rad_s, status.velocity_rad_s,
                  quantum(m.v_min, m.v_max, m.v_bits))
    assert _close(got.current_a, status.current_a,
                  quantum(m.reply_effort_min, m.reply_effort_max, 12) / k)
    temp_q = 100.0 / 255.0 if m.temperature == "scaled100" else 1.0
    assert _close(got.temperature_c, status.temperature_c, temp_q)
    assert got.error_code == status.error_code


# --- encoder fuzz ------------------------------------------------------------------------

@settings(FUZZ, max_examples=N_ENCODE)
@given(prof=st.sampled_from(MIT), mid=motor_ids,
       vals=st.tuples(any_floats, any_floats, any_floats, any_floats, any_floats))
def test_mit_encoder_fuzz(prof: FirmwareProfile, mid: int,
                          vals: tuple[float, float, float, float, float]) -> None:
    try:
        frame = protocol.make_mit(prof, mid, MitCommand(*vals))
    except EncodeError:
        assert not all(_is_finite(x) for x in vals), f"finite {vals} refused"
        return
    assert all(_is_finite(x) for x in vals), f"non-finite {vals} accepted"
    assert len(frame.data) == 8
    got = protocol.decode_command(prof, frame)
    if isinstance(got, MitSpecial):
        pytest.fail(f"command decoded as special frame: {frame}")
    assert isinstance(got, MitCommand)
    for g, v, (lo, hi, bits) in zip(_as_tuple(got), vals, _mit_fields(prof), strict=True):
        assert _close(g, clamp(float(v), lo, hi), quantum(lo, hi, bits))


@settings(FUZZ, max_examples=N_CURRENT_CMD)
@given(prof=st.sampled_from(list(PROFILES.values())), mid=motor_ids, amps=any_floats)
def test_current_command_fuzz(prof: FirmwareProfile, mid: int, amps: float) -> None:
    zero = protocol.make_zero_current(prof, mid)
    assert len(zero.data) <= 8
    try:
        frame = protocol.make_current_command(prof, mid, amps)
    except EncodeError:
        assert not _is_finite(amps), f"finite {amps!r} refused"
        return
    assert _is_finite(amps), f"non-finite {amps!r} accepted"
    assert len(frame.data) <= 8
    assert frame.is_extended == zero.is_extended
    assert frame.arbitration_id == zero.arbitration_id
    got = protocol.decode_command(prof, frame)
    if prof.family == "servo":
        s = prof.servo
        assert s is not None
        assert isinstance(got, ServoCommand)
        assert got.packet is ServoPacket.CURRENT
        assert _close(got.value, clamp(float(amps), -s.current_max_a, s.current_max_a),
                      1 / s.current_scale)
    else:
        m = prof.mit
        assert m is not None
        assert isinstance(got, MitCommand)
        # a pure torque command: zero gains (P and V are then irrelevant to the motor)
        assert got.kp == m.kp_min == 0.0
        assert got.kd == m.kd_min == 0.0
        want = clamp(float(amps) * prof.motor.output_torque_per_amp
                     if abs(float(amps)) < 1e300 else math.copysign(m.t_max, float(amps)),
                     m.t_min, m.t_max)
        assert _close(got.torque_nm, want, quantum(m.t_min, m.t_max, m.t_bits))
