"""Property tests (hypothesis) for the AK CAN codec.

(a) round trips: encode -> decode within one quantum, for every servo packet, for MIT
    commands on every MIT profile, for the servo-format status frame and the MIT V1 reply;
(b) totality: the decoders, fed any arbitration id and any payload, return a value or raise
    ProtocolError; the make_* encoders, fed any float (NaN, inf, huge, subnormal), return a
    frame of at most 8 bytes whose values are clamped, or raise EncodeError.

How the >= 10,000 cases per run are reached (every @settings below is explicit, so no
hypothesis profile can lower it):
    decoder totality, 0-8 byte payloads: 3 families x 2500  = 7500
    decoder totality, 9-64 byte payloads:                      500
    servo encoder fuzz                  :                     1000
    MIT encoder fuzz                    :                     1000
    make_current_command / zero fuzz    :                      400
    servo round trip                    :                      800
    MIT round trip                      : 3 profiles x 300  =  900
    status round trip                   :                      400
    MIT V1 reply round trip             :                      400
    total                                                   = 12900
(max_examples is an upper bound: hypothesis only stops early when a strategy's space is
exhausted, which none of these is.) test_example_budget checks the sum.
"""

from __future__ import annotations

import math
import struct
import sys
from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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
from qdd_appliance.protocol.profiles import FirmwareProfile, available_profiles, load_profile
from qdd_appliance.protocol.scaling import clamp, quantum

PROFILES: dict[str, FirmwareProfile] = {n: load_profile(n) for n in available_profiles()}
FAMILIES = ("servo", "mit-v1", "mit-v3")
BY_FAMILY: dict[str, list[FirmwareProfile]] = {
    f: [p for p in PROFILES.values() if p.family == f] for f in FAMILIES
}
SERVO = BY_FAMILY["servo"]
MIT = BY_FAMILY["mit-v1"] + BY_FAMILY["mit-v3"]
MIT_V1 = BY_FAMILY["mit-v1"]
STATUS_PROFILES = BY_FAMILY["servo"] + BY_FAMILY["mit-v3"]  # servo-format feedback

N_DECODE = 2500
N_DECODE_BIG = 500
N_ENCODE = 1000
N_CURRENT_CMD = 400
N_RT_SERVO = 800
N_RT_MIT = 300
N_RT_STATUS = 400
N_RT_MIT_REPLY = 400

FUZZ = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Slack for float rounding on top of "one quantum".
EPS = 1e-9

motor_ids = st.integers(0, 255)


def _close(got: float, want: float, q: float) -> bool:
    return abs(got - want) <= q * (1 + EPS) + EPS * max(1.0, abs(want))


def test_example_budget() -> None:
    total = (len(FAMILIES) * N_DECODE + N_DECODE_BIG + 2 * N_ENCODE + N_CURRENT_CMD
             + N_RT_SERVO + len(MIT) * N_RT_MIT + N_RT_STATUS + N_RT_MIT_REPLY)
    assert total >= 10_000
    for family in FAMILIES:
        assert BY_FAMILY[family], f"no shipped profile of family {family}"


# --- (a) round trips ----------------------------------------------------------------------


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
    makers: dict[ServoPacket, Callable[..., CanFrame]] = {
        ServoPacket.DUTY: protocol.make_duty,
        ServoPacket.CURRENT: protocol.make_current,
        ServoPacket.CURRENT_BRAKE: protocol.make_current_brake,
        ServoPacket.RPM: protocol.make_rpm,
        ServoPacket.POSITION: protocol.make_position,
        ServoPacket.POSITION_VELOCITY: protocol.make_position_velocity,
    }
    return makers[packet](prof, mid, *vals)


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


def _mit_fields(prof: FirmwareProfile) -> list[tuple[float, float, int]]:
    m = prof.mit
    assert m is not None
    return [(m.p_min, m.p_max, m.p_bits), (m.v_min, m.v_max, m.v_bits),
            (m.kp_min, m.kp_max, m.kp_bits), (m.kd_min, m.kd_max, m.kd_bits),
            (m.t_min, m.t_max, m.t_bits)]


def _mit_values(prof: FirmwareProfile) -> st.SearchStrategy[tuple[float, ...]]:
    return st.tuples(*(st.floats(lo, hi, allow_nan=False, allow_infinity=False)
                       for lo, hi, _ in _mit_fields(prof)))


def _as_tuple(c: MitCommand) -> tuple[float, float, float, float, float]:
    return (c.position_rad, c.velocity_rad_s, c.kp, c.kd, c.torque_nm)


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


# --- (b) decoder totality -----------------------------------------------------------------


def _interesting_bases() -> list[int]:
    bases = {0}
    for p in PROFILES.values():
        bases.update({p.ids.command_base, p.ids.reply_base})
    return sorted(bases)


arbitration_ids = st.one_of(
    st.integers(0, 0x1FFFFFFF),
    st.integers(0, 0x7FF),
    st.integers(0x800, 0xFFFF),  # above 11 bits: must be refused on standard frames
    # near the ids the profiles use: base | (packet << 8) | motor id
    st.builds(lambda b, low: b | low, st.sampled_from(_interesting_bases()),
              st.integers(0, 0xFFFF)),
)

payloads = st.one_of(
    st.binary(min_size=0, max_size=8),
    st.binary(min_size=8, max_size=8),
    st.sampled_from([b"\xff" * 7 + bytes([c]) for c in (0xFC, 0xFD, 0xFE, 0xFF, 0x00)]),
    st.sampled_from([b"", b"\x00", b"\x01", b"\x02", b"\x00" * 8, b"\xff" * 8]),
)

frames = st.builds(CanFrame, arbitration_ids, payloads, st.booleans())


@st.composite
def profile_and_frame(draw: st.DrawFn, family: str) -> tuple[FirmwareProfile, CanFrame]:
    """A profile of ``family`` and a frame: half fully arbitrary, half shaped like the ids
    that profile uses (so the decoders' accepting paths are exercised too)."""
    prof = draw(st.sampled_from(BY_FAMILY[family]))
    if draw(st.booleans()):
        return prof, draw(frames)
    ids = prof.ids
    mid = draw(st.integers(0, 0xFF))
    packet = draw(st.one_of(st.integers(0, 7), st.integers(0, 0xFF)))
    aid = draw(st.sampled_from([
        ids.command_base | (packet << 8) | mid if prof.family == "servo"
        else ids.command_base | mid,
        ids.reply_base | mid,
        ids.reply_base,
    ]))
    extended = draw(st.one_of(st.just(ids.extended), st.booleans()))
    return prof, CanFrame(aid, draw(payloads), extended)
big_frames = st.builds(CanFrame, arbitration_ids, st.binary(min_size=9, max_size=64),
                       st.booleans())


def _check_command(prof: FirmwareProfile, got: object) -> None:
    """A decoded command is well-formed and saturated to the profile's ranges."""
    if isinstance(got, ServoCommand):
        s = prof.servo
        assert prof.family == "servo"
        assert s is not None
        assert 0 <= got.motor_id <= 255
        assert all(math.isfinite(x) for x in (got.value, got.speed_erpm, got.accel_erpm_s2))
        limit = {
            ServoPacket.DUTY: (-s.duty_max, s.duty_max),
            ServoPacket.CURRENT: (-s.current_max_a, s.current_max_a),
            ServoPacket.CURRENT_BRAKE: (0.0, s.brake_current_max_a),
            ServoPacket.RPM: (-s.erpm_max, s.erpm_max),
            ServoPacket.POSITION: (-s.position_max_deg, s.position_max_deg),
            ServoPacket.SET_ORIGIN: (min(s.origin_modes), max(s.origin_modes)),
            ServoPacket.POSITION_VELOCITY: (-s.position_max_deg, s.position_max_deg),
        }[got.packet]
        assert limit[0] <= got.value <= limit[1]
        assert -s.erpm_max <= got.speed_erpm <= s.erpm_max
        assert got.accel_erpm_s2 >= 0
    elif isinstance(got, MitSpecial):
        assert prof.family == "mit-v1"
    else:
        assert isinstance(got, MitCommand)
        assert prof.family.startswith("mit")
        for g, (lo, hi, _) in zip(_as_tuple(got), _mit_fields(prof), strict=True):
            assert lo - EPS <= g <= hi + EPS


def _check_status(got: object) -> None:
    assert isinstance(got, MotorStatus)
    assert 0 <= got.motor_id <= 255
    assert 0 <= got.error_code <= 255
    assert all(math.isfinite(x) for x in (got.position_rad, got.velocity_rad_s, got.current_a))


def _total(prof: FirmwareProfile, frame: CanFrame) -> None:
    """Both decoders either return a value or raise ProtocolError: nothing else."""
    for decode, check in ((protocol.decode_command, lambda g: _check_command(prof, g)),
                          (protocol.decode_reply, _check_status)):
        try:
            got = decode(prof, frame)
        except ProtocolError:
            continue
        except Exception as exc:  # anything but ProtocolError is a bug
            pytest.fail(f"{decode.__name__}({prof.name}, {frame!r}) raised "
                        f"{type(exc).__name__}: {exc}")
        check(got)
        # what decodes was a legal CAN frame
        assert len(frame.data) <= 8
        assert frame.arbitration_id <= (0x1FFFFFFF if frame.is_extended else 0x7FF)


@pytest.mark.parametrize("family", FAMILIES)
def test_decoders_total(family: str) -> None:
    @settings(FUZZ, max_examples=N_DECODE)
    @given(case=profile_and_frame(family))
    def check(case: tuple[FirmwareProfile, CanFrame]) -> None:
        _total(*case)

    check()


@settings(FUZZ, max_examples=N_DECODE_BIG)
@given(prof=st.sampled_from(list(PROFILES.values())), frame=big_frames)
def test_decoders_refuse_oversized_payloads(prof: FirmwareProfile, frame: CanFrame) -> None:
    for decode in (protocol.decode_command, protocol.decode_reply):
        try:
            decode(prof, frame)
        except ProtocolError:
            continue
        except Exception as exc:
            pytest.fail(f"{decode.__name__} raised {type(exc).__name__}: {exc}")
        pytest.fail(f"{decode.__name__} accepted a {len(frame.data)}-byte payload")


@pytest.mark.parametrize("prof", list(PROFILES.values()), ids=lambda p: p.name)
def test_decoders_on_every_profile_smoke(prof: FirmwareProfile) -> None:
    # deterministic coverage of every profile, whatever hypothesis draws
    for ext in (False, True):
        for aid in (0, 0x68, 0x168, 0x668, 0x868, 0x2968, 0x7FF, 0x800, 0x1FFFFFFF):
            for data in (b"", b"\x00", b"\xff" * 7 + b"\xfc", bytes(range(8)), b"\x00" * 9):
                _total(prof, CanFrame(aid, data, ext))


# --- (b) encoder fuzz ---------------------------------------------------------------------

any_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, sys.float_info.max, -sys.float_info.max,
                     1e300, -1e300, 5e-324, -0.0, 0.0]),
    st.floats(-1e6, 1e6),
    st.integers(-(2**40), 2**40),
    st.integers(-(10**400), 10**400),  # beyond the float range: EncodeError
)


def _is_finite(x: float) -> bool:
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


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
