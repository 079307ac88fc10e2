"""Property tests (hypothesis) for the AK CAN codec's decoders: totality.

The decoders, fed any arbitration id and any payload (0-8 bytes, and oversized ones), on
every profile, return a value or raise ProtocolError.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance import protocol
from qdd_appliance.errors import ProtocolError
from qdd_appliance.protocol import (
    CanFrame,
    MitCommand,
    MitSpecial,
    MotorStatus,
    ServoCommand,
    ServoPacket,
)
from qdd_appliance.protocol.profiles import FirmwareProfile

from .fuzzhelp import (
    BY_FAMILY,
    EPS,
    FAMILIES,
    FUZZ,
    N_DECODE,
    N_DECODE_BIG,
    PROFILES,
    _as_tuple,
    _mit_fields,
)

# --- decoder totality --------------------------------------------------------------------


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
