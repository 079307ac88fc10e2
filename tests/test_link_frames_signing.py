"""MAVLink 2 frames: signing (tampering, replay, clocks), the command expiry and request id."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.errors import FrameError
from qdd_appliance.link import builders, frames, texts
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import LinkCounters, MavCodec, SigningConfig

from .framehelp import (
    KEY,
    OTHER_KEY,
    T0,
    FakeClock,
    _frame,
    counts,
    f32,
    fix_crc,
    signed_pair,
)

# -- signing ------------------------------------------------------------------------------

def test_signed_frame_is_accepted_and_carries_our_clock() -> None:
    clock = FakeClock()
    app, op = signed_pair(clock, link_id=4)
    frame = app.pack(texts.statustext(6, "signed"))
    assert frame[2] & 0x01
    assert frame[-13] == 4
    assert int.from_bytes(frame[-12:-6], "little") == frames.signing_timestamp(T0)
    got = op.parse(frame)
    assert got[0].get_signed() and got[0].get_link_id() == 4
    counts(op.counters)


def test_unsigned_frame_is_refused_when_a_key_is_set() -> None:
    _, op = signed_pair(FakeClock())
    assert op.parse(_frame()) == []
    counts(op.counters, unsigned=1)


def test_wrong_key_is_refused() -> None:
    clock = FakeClock()
    app, op = signed_pair(clock, key=OTHER_KEY)
    assert op.parse(app.pack(texts.statustext(6, "x"))) == []
    counts(op.counters, bad_signature=1)


@pytest.mark.parametrize("where", ["payload", "link_id", "timestamp", "signature"])
def test_tampered_frame_is_refused(where: str) -> None:
    clock = FakeClock()
    app, op = signed_pair(clock)
    frame = bytearray(app.pack(texts.statustext(6, "tamper me")))
    offset = {"payload": 11, "link_id": -13, "timestamp": -11, "signature": -1}[where]
    frame[offset] ^= 0x01
    if where == "payload":
        fix_crc(frame)  # so that only the signature can catch it
    assert op.parse(bytes(frame)) == []
    counts(op.counters, bad_signature=1)


def test_replayed_and_reordered_frames_are_refused() -> None:
    clock = FakeClock()
    app, op = signed_pair(clock)
    first = app.pack(texts.statustext(6, "1"))
    clock.t += 0.5
    second = app.pack(texts.statustext(6, "2"))
    assert len(op.parse(first)) == 1
    assert op.parse(first) == []
    assert len(op.parse(second)) == 1
    assert op.parse(first) == []  # older than the stream's last
    counts(op.counters, replayed=2)
    assert op.counters.accepted == 2


def test_streams_are_per_system_component_and_link() -> None:
    clock = FakeClock()
    a = MavCodec(1, 25, signing=SigningConfig(KEY, link_id=1), clock=clock)
    b = MavCodec(1, 25, signing=SigningConfig(KEY, link_id=2), clock=FakeClock(T0 - 30))
    _, op = signed_pair(clock)
    assert len(op.parse(a.pack(texts.statustext(6, "a")))) == 1
    assert len(op.parse(b.pack(texts.statustext(6, "b")))) == 1  # older, but its own stream
    counts(op.counters)


def test_frames_from_a_standing_clock_stay_in_order() -> None:
    clock = FakeClock()
    app, op = signed_pair(clock)
    burst = [app.pack(texts.statustext(6, str(k))) for k in range(5)]
    clock.t -= 10.0  # the clock steps back: timestamps must not
    burst.append(app.pack(texts.statustext(6, "after the step")))
    stamps = [int.from_bytes(f[-12:-6], "little") for f in burst]
    assert stamps == sorted(set(stamps))
    assert len(op.parse(b"".join(burst))) == 6
    counts(op.counters)


@pytest.mark.parametrize(("age_s", "ok"), [(59.0, True), (61.0, False)])
def test_frames_older_than_a_minute_are_refused(age_s: float, ok: bool) -> None:
    sender = MavCodec(1, 25, signing=SigningConfig(KEY), clock=FakeClock(T0 - age_s))
    _, op = signed_pair(FakeClock(T0))
    assert len(op.parse(sender.pack(texts.statustext(6, "late")))) == int(ok)
    counts(op.counters, too_old=0 if ok else 1)


def test_old_frames_are_refused_on_a_known_stream_too() -> None:
    clock = FakeClock()
    app, op = signed_pair(clock)
    assert len(op.parse(app.pack(texts.statustext(6, "now")))) == 1
    clock.t += 1.0
    held = app.pack(texts.statustext(6, "held back"))
    clock.t += 90.0
    assert op.parse(held) == []  # newer than the stream's last, but 90 s old
    counts(op.counters, too_old=1)


def test_a_forged_future_frame_does_not_lock_out_the_real_sender() -> None:
    clock = FakeClock()
    forger = MavCodec(1, 25, signing=SigningConfig(OTHER_KEY), clock=FakeClock(T0 + 86400))
    app, op = signed_pair(clock)
    assert op.parse(forger.pack(texts.statustext(6, "forged"))) == []
    assert len(op.parse(app.pack(texts.statustext(6, "real")))) == 1
    counts(op.counters, bad_signature=1)


def test_a_receiver_without_a_key_reads_signed_frames() -> None:
    app, _ = signed_pair(FakeClock())
    assert len(MavCodec(2, 1).parse(app.pack(texts.statustext(6, "x")))) == 1


# -- command expiry and request id ---------------------------------------------------------

def test_float32_cannot_carry_unix_time_but_the_split_can() -> None:
    t = T0 + 12.3456
    assert abs(f32(t) - t) > 1.0  # why one float32 param is not enough
    p6, p7 = builders.encode_expiry(t)
    assert (f32(p6), f32(p7)) == (p6, p7)
    decoded = builders.decode_expiry(f32(p6), f32(p7))
    assert decoded is not None and t - 1 / 256 < decoded <= t


@settings(max_examples=500, deadline=None)
@given(st.floats(0, 2.0**40 - 1, allow_nan=False))
def test_expiry_round_trips_through_float32_and_never_grows(t: float) -> None:
    p6, p7 = builders.encode_expiry(t)
    assert (f32(p6), f32(p7)) == (p6, p7)
    decoded = builders.decode_expiry(p6, p7)
    if t < builders.EXPIRY_STEP_S:  # rounds down to (0, 0), which means "no expiry"
        assert decoded is None
        return
    assert decoded is not None and t - builders.EXPIRY_STEP_S < decoded <= t


@given(st.floats(), st.floats())
def test_decode_expiry_is_total(p6: float, p7: float) -> None:
    got = builders.decode_expiry(p6, p7)
    assert got is None or (math.isfinite(got) and got > 0)


@pytest.mark.parametrize(("p6", "p7"), [(0.0, 0.0), (math.nan, 5.0), (5.0, math.nan),
                                        (-1.0, 5.0), (1.5, 5.0), (5.0, 65536.0),
                                        (5.0, -0.5), (2.0**24, 0.0), (math.inf, 0.0)])
def test_missing_or_malformed_expiry_decodes_to_none(p6: float, p7: float) -> None:
    assert builders.decode_expiry(p6, p7) is None


def test_encode_expiry_refuses_nonsense() -> None:
    for bad in (math.nan, math.inf, -1.0, 2.0**40):
        with pytest.raises(FrameError):
            builders.encode_expiry(bad)


def test_command_long_carries_request_id_and_expiry_over_the_wire() -> None:
    clock = FakeClock()
    app, op = signed_pair(clock)
    cmd = builders.command_long(qdd.MAV_CMD_QDD_SET_FORCE, target_system=1, target_component=25,
                              expires_at=T0 + 2.5, request_id=2**24 - 1, params=(7.5, math.nan))
    got = app.parse(op.pack(cmd))[0]
    assert got.get_type() == "COMMAND_LONG" and got.command == 59902
    assert got.param1 == 7.5 and math.isnan(got.param2) and got.param3 == 0.0
    assert builders.decode_request_id(got.param5) == 2**24 - 1
    assert builders.decode_expiry(got.param6, got.param7) == T0 + 2.5
    estop = builders.command_long(qdd.MAV_CMD_QDD_ESTOP, target_system=1, target_component=25,
                                expires_at=None)
    assert builders.decode_expiry(estop.param6, estop.param7) is None
    with pytest.raises(FrameError):
        builders.command_long(59900, target_system=1, target_component=25, expires_at=T0,
                            params=(1, 2, 3, 4, 5))
    with pytest.raises(FrameError):
        builders.command_long(59900, target_system=1, target_component=25, expires_at=T0,
                            request_id=2**24)


@pytest.mark.parametrize(("p5", "rid"), [(0.0, 0), (1.0, 1), (2.0**24 - 1, 2**24 - 1),
                                         (2.0**24, 0), (1.5, 0), (-3.0, 0), (math.nan, 0)])
def test_decode_request_id(p5: float, rid: int) -> None:
    assert builders.decode_request_id(p5) == rid


def test_counters_rejected_sums_the_reasons() -> None:
    c = LinkCounters(sent=5, accepted=3, garbage_bytes=9, lost=2, bad_crc=1, replayed=2,
                     unsigned=4)
    assert c.rejected() == 7



def test_the_text_joiner_reassembles_chunks_in_any_order() -> None:
    text = "é" + "reason " * 40  # 281 bytes: six chunks, one character split-safe
    chunks = texts.statustext_chunks(4, text, chunk_id=9, max_chunks=256)
    codec = frames.MavCodec(1, 25)
    tx = frames.MavCodec(1, 25)
    msgs = [m for c in chunks for m in codec.parse(tx.pack(c))]
    joiner = texts.TextJoiner()
    order = [msgs[1], msgs[0], *msgs[2:]]
    got = [joiner.add(m) for m in order]
    assert got[:-1] == [None] * (len(order) - 1) and got[-1] == text
    assert joiner.add(codec.parse(tx.pack(texts.statustext(6, "short")))[0]) == "short"


def test_parse_gives_up_on_a_payload_of_bad_candidates() -> None:
    tx, rx = frames.MavCodec(255, 190), frames.MavCodec(1, 25)
    hb = tx.pack(builders.heartbeat(qdd.QDD_STATE_STANDBY, armed=False,
                                  system_status=qdd.MAV_STATE_STANDBY))
    assert rx.parse(b"\xfd" * 2048 + hb, give_up_after=16) == []  # not scanned to the end
    assert (rx.counters.bad_flags, rx.counters.garbage_bytes) == (1, 2047 + len(hb))
    assert len(rx.parse(b"\xfd" * 5 + hb, give_up_after=16)) == 1  # a little garbage: found
