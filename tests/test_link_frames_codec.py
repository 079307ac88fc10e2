"""MAVLink 2 frames: each QDD message round-trips, stock pymavlink reads us, the codec parses."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as stock

from qdd_appliance.errors import FrameError, LinkError, QddError, SignatureError
from qdd_appliance.link import builders, frames, texts
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import MavCodec, SigningConfig

from .framehelp import (
    KEY,
    FakeClock,
    _fields,
    _frame,
    _samples,
    counts,
    signed_pair,
)


def test_there_is_a_sample_of_every_qdd_message() -> None:
    names = {cls.msgname for cls in qdd.mavlink_map.values() if cls.msgname.startswith("QDD_")}
    assert names == set(_samples())


@pytest.mark.parametrize("name", sorted(_samples()))
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_every_qdd_message_round_trips(name: str, signed: bool) -> None:
    clock = FakeClock()
    if signed:
        app, op = signed_pair(clock)
    else:
        app, op = MavCodec(1, 25), MavCodec(255, 190)
    msg = _samples()[name]
    got = op.parse(app.pack(msg))
    assert len(got) == 1
    assert got[0].get_type() == name
    assert (got[0].get_srcSystem(), got[0].get_srcComponent()) == (1, 25)
    assert got[0].get_signed() is signed
    assert _fields(got[0]) == _fields(msg)
    counts(op.counters)
    assert op.counters.accepted == 1


def test_probe_state_keeps_nan_for_a_missing_ft300() -> None:
    got = MavCodec(2, 1).parse(MavCodec(1, 25).pack(_samples()["QDD_PROBE_STATE"]))
    assert math.isnan(got[0].force_ft)
    assert got[0].time_boot_us == 12_345_678


def test_event_text_is_cut_to_50_bytes_without_splitting_a_character() -> None:
    msg = builders.event(1.0, 1, from_state=0, to_state=1, fault_flags=0,
                       cause=qdd.QDD_EVENT_CAUSE_SELFTEST, text="x" + "é" * 40)
    assert texts.text_of(msg) == "x" + "é" * 24  # the 25th "é" would need bytes 50-51
    got = MavCodec(2, 1).parse(MavCodec(1, 25).pack(msg))[0]
    assert texts.text_of(got) == "x" + "é" * 24
    with pytest.raises(FrameError):
        builders.event(1.0, 1, from_state=0, to_state=9, fault_flags=0, cause=0, text="")
    with pytest.raises(FrameError):
        builders.event(1.0, 2**32, from_state=0, to_state=1, fault_flags=0, cause=0, text="")


def test_high_latency_saturates_instead_of_wrapping() -> None:
    msg = builders.high_latency(
        1e12, state=qdd.QDD_STATE_ARMED, fault_flags=0, force_setpoint=1000.0,
        force_mean=-1000.0, force_max=math.nan, position_mm=-5.0, temperature_c=300.0,
        events=70_000, last_event_seq=0)
    got = MavCodec(2, 1).parse(MavCodec(1, 25).pack(msg))[0]
    assert (got.force_setpoint, got.force_mean, got.force_max) == (32767, -32767, -32768)
    assert (got.position, got.temperature, got.events) == (0, 127, 65535)
    hot = builders.high_latency(0.0, state=1, fault_flags=0, force_setpoint=5.004,
                              force_mean=0, force_max=0, position_mm=100.0,
                              temperature_c=-300.0, events=-1, last_event_seq=0)
    assert (hot.force_setpoint, hot.position, hot.temperature, hot.events) == (500, 65534,
                                                                               -127, 0)
    assert builders.high_latency(0.0, state=1, fault_flags=0, force_setpoint=0, force_mean=0,
                               force_max=0, position_mm=math.nan, temperature_c=math.nan,
                               events=0, last_event_seq=0).temperature == -128


def test_time_fields() -> None:
    assert frames.boot_ms(1.5) == 1500
    assert frames.boot_ms(2**32 / 1000 + 1.0) == 1000  # wraps like MAVLink's time_boot_ms
    assert frames.boot_ms(math.nan) == frames.boot_ms(-1.0) == 0
    assert frames.boot_us(3.000001) == 3_000_001
    assert frames.signing_timestamp(frames.SIGNING_EPOCH_UNIX + 1.5) == 150_000
    assert frames.signing_timestamp(0.0) == 0


# -- any MAVLink tool can read us ---------------------------------------------------------

def stock_parse(data: bytes, key: bytes | None = None) -> list[stock.MAVLink_message]:
    mav = stock.MAVLink(None)
    if key is not None:
        mav.signing.secret_key = key
    return mav.parse_buffer(data) or []


def test_stock_pymavlink_reads_heartbeat() -> None:
    codec = MavCodec(7, 25)
    armed = stock_parse(codec.pack(builders.heartbeat(
        qdd.QDD_STATE_IN_CONTACT, armed=True, system_status=qdd.MAV_STATE_ACTIVE)))[0]
    assert armed.get_type() == "HEARTBEAT"
    assert (armed.get_srcSystem(), armed.get_srcComponent()) == (7, 25)
    assert armed.autopilot == stock.MAV_AUTOPILOT_INVALID == 8
    assert armed.type == stock.MAV_TYPE_SERVO
    assert armed.base_mode == (stock.MAV_MODE_FLAG_SAFETY_ARMED
                               | stock.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert armed.custom_mode == 3 and armed.system_status == stock.MAV_STATE_ACTIVE
    assert armed.mavlink_version == 3
    safe = stock_parse(codec.pack(builders.heartbeat(
        qdd.QDD_STATE_FAULT, armed=False, system_status=qdd.MAV_STATE_EMERGENCY)))[0]
    assert safe.base_mode == stock.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert (safe.custom_mode, safe.system_status) == (5, stock.MAV_STATE_EMERGENCY)
    with pytest.raises(FrameError, match="QDD_STATE"):
        builders.heartbeat(6, armed=False, system_status=3)
    with pytest.raises(FrameError, match="MAV_STATE"):
        builders.heartbeat(1, armed=False, system_status=9)


def test_stock_pymavlink_reads_statustext_and_its_chunks() -> None:
    codec = MavCodec(1, 25)
    one = stock_parse(codec.pack(texts.statustext(qdd.MAV_SEVERITY_WARNING, "x" * 80)))[0]
    assert (one.severity, one.text, one.id, one.chunk_seq) == (4, "x" * 50, 0, 0)
    text = "force limit tripped: " + "0123456789" * 11  # 131 bytes: 3 chunks
    chunks = texts.statustext_chunks(qdd.MAV_SEVERITY_CRITICAL, text, chunk_id=77)
    got = [stock_parse(codec.pack(c))[0] for c in chunks]
    assert [(m.id, m.chunk_seq) for m in got] == [(77, 0), (77, 1), (77, 2)]
    assert "".join(m.text for m in got) == text
    assert len(got[-1].text) < 50  # the null that ends a chunked text is on the wire


def test_statustext_chunks_edge_cases() -> None:
    short = texts.statustext_chunks(6, "ok", chunk_id=1)
    assert [(m.id, m.chunk_seq, m.text) for m in short] == [(0, 0, "ok")]
    exact = texts.statustext_chunks(6, "y" * 100, chunk_id=2)
    assert [len(m.text) for m in exact] == [50, 50, 0]  # an empty chunk says "the end"
    utf = texts.statustext_chunks(6, "€" * 40, chunk_id=3)  # 120 bytes of 3-byte chars
    rx = MavCodec(2, 1)
    got = [rx.parse(MavCodec(1, 25).pack(m))[0] for m in utf]
    assert "".join(texts.text_of(m) for m in got) == "€" * 40
    assert all(len(texts.text_of(m).encode()) <= 50 for m in utf)
    capped = texts.statustext_chunks(6, "z" * 1000, chunk_id=4, max_chunks=2)
    assert [len(m.text) for m in capped] == [50, 49]
    with pytest.raises(FrameError):
        texts.statustext_chunks(6, "z" * 60, chunk_id=0)
    with pytest.raises(FrameError):
        texts.statustext(8, "bad severity")


def test_stock_pymavlink_reads_command_ack_with_its_extensions() -> None:
    ack = builders.command_ack(qdd.MAV_CMD_QDD_SET_FORCE, qdd.MAV_RESULT_DENIED,
                             progress=qdd.QDD_CMD_REASON_EXPIRED, result_param2=123456,
                             target_system=255, target_component=190)
    got = stock_parse(MavCodec(1, 25).pack(ack))[0]
    assert got.get_type() == "COMMAND_ACK"
    assert (got.command, got.result, got.progress, got.result_param2) == (
        59902, stock.MAV_RESULT_DENIED, 1, 123456)
    assert (got.target_system, got.target_component) == (255, 190)
    with pytest.raises(FrameError):
        builders.command_ack(1, 99, target_system=1, target_component=1)
    with pytest.raises(FrameError):
        builders.command_ack(1, 0, target_system=256, target_component=1)


def test_stock_pymavlink_verifies_our_signature_and_we_verify_its() -> None:
    clock = FakeClock()
    app, op = signed_pair(clock, link_id=9)
    got = stock_parse(app.pack(texts.statustext(6, "hi")), key=KEY)
    assert got and got[0].get_signed() and got[0].get_link_id() == 9
    tool = stock.MAVLink(None, srcSystem=200, srcComponent=1)
    tool.signing.secret_key, tool.signing.sign_outgoing = KEY, True
    tool.signing.timestamp = frames.signing_timestamp(clock())
    accepted = op.parse(stock.MAVLink_statustext_message(6, b"from a tool").pack(tool))
    assert [m.text for m in accepted] == ["from a tool"]


# -- the codec ----------------------------------------------------------------------------

def test_pack_advances_seq_per_sender_and_wraps() -> None:
    codec, other = MavCodec(1, 25), MavCodec(1, 26)
    seqs = [codec.pack(texts.statustext(6, "s"))[4] for _ in range(258)]
    assert seqs[:3] == [0, 1, 2] and seqs[255:] == [255, 0, 1]
    assert other.pack(texts.statustext(6, "s"))[4] == 0
    assert codec.counters.sent == 258


def test_parse_counts_sequence_gaps() -> None:
    sender, rx = MavCodec(1, 25), MavCodec(2, 1)
    packed = [sender.pack(texts.statustext(6, str(k))) for k in range(10)]
    assert len(rx.parse(b"".join(packed[:3] + packed[6:]))) == 7
    assert rx.counters.lost == 3


def test_pack_refuses_values_that_do_not_fit() -> None:
    bad = qdd.MAVLink_qdd_event_message(0, -1, 0, 0, 0, 0, 0.0, 0.0, 0.0, b"")
    with pytest.raises(FrameError, match="QDD_EVENT"):
        MavCodec(1, 25).pack(bad)


def test_codec_configuration_errors() -> None:
    with pytest.raises(SignatureError):
        SigningConfig(b"short")
    with pytest.raises(SignatureError):
        SigningConfig(KEY, link_id=256)
    with pytest.raises(SignatureError):
        SigningConfig(KEY, max_age_s=120.0)
    with pytest.raises(SignatureError):
        MavCodec(1, 25, signing=SigningConfig(KEY))  # no clock
    with pytest.raises(FrameError):
        MavCodec(0, 25)
    assert issubclass(SignatureError, LinkError) and issubclass(FrameError, LinkError)
    assert issubclass(LinkError, QddError) and LinkError.code == "link"
    assert KEY.hex() not in repr(SigningConfig(KEY)) and str(KEY) not in repr(SigningConfig(KEY))


def test_garbage_before_a_frame_does_not_swallow_it() -> None:
    rx = MavCodec(2, 1)
    junk = bytes([0x00, 0xFD, 0x30, 0x00, 0x00, 0x11, 0xFD, 0x05, 0x07])  # two fake starts
    got = rx.parse(junk + _frame() + b"\x01\x02")
    assert [m.text for m in got] == ["a frame"]
    assert rx.counters.accepted == 1 and rx.counters.rejected() == 1
    assert rx.counters.garbage_bytes == len(junk) - 1 + 2


def test_truncated_frame_is_counted_once() -> None:
    rx = MavCodec(2, 1)
    good, cut = _frame(), _frame()[:-3]
    assert len(rx.parse(good + cut)) == 1
    counts(rx.counters, truncated=1)
    assert rx.parse(good[:5]) == []
    counts(rx.counters, truncated=2)


def test_bad_crc_is_counted_and_the_next_frame_survives() -> None:
    rx = MavCodec(2, 1)
    bad = bytearray(_frame())
    bad[12] ^= 0x20
    assert [m.text for m in rx.parse(bytes(bad) + _frame())] == ["a frame"]
    counts(rx.counters, bad_crc=1)


def test_unknown_message_and_bad_flags_are_counted() -> None:
    rx = MavCodec(2, 1)
    unknown = bytes([0xFD, 2, 0, 0, 0, 1, 1, 0x87, 0xD6, 0x12, 0xAA, 0xBB, 0x00, 0x00])
    assert rx.parse(unknown) == []
    counts(rx.counters, unknown=1)
    flagged = bytearray(_frame())
    flagged[2] = 0x02
    assert rx.parse(bytes(flagged)) == []
    counts(rx.counters, unknown=1, bad_flags=1)


def test_mavlink1_frames_are_not_accepted() -> None:
    v1 = stock.MAVLink_statustext_message(6, b"old").pack(stock.MAVLink(None, 1, 1),
                                                          force_mavlink1=True)
    rx = MavCodec(2, 1)
    assert rx.parse(v1) == []
    assert rx.counters.accepted == 0


def test_crc_is_checked_even_when_pymavlink_is_told_to_ignore_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(qdd, "MAVLINK_IGNORE_CRC", 1)
    bad = bytearray(_frame())
    bad[-1] ^= 0xFF
    rx = MavCodec(2, 1)
    assert rx.parse(bytes(bad)) == []
    counts(rx.counters, bad_crc=1)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=400))
def test_parse_never_raises_on_arbitrary_bytes(data: bytes) -> None:
    for rx in (MavCodec(2, 1), MavCodec(2, 1, signing=SigningConfig(KEY), clock=FakeClock())):
        got = rx.parse(data)
        assert len(got) == rx.counters.accepted


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=60), st.binary(max_size=60))
def test_a_frame_in_noise_is_always_found(prefix: bytes, suffix: bytes) -> None:
    rx = MavCodec(2, 1)
    got = rx.parse(prefix + _frame() + suffix)
    assert "a frame" in [m.text for m in got]


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=40), st.integers(0, 40))
def test_parse_never_raises_on_mutated_signed_frames(patch: bytes, at: int) -> None:
    clock = FakeClock()
    app, op = signed_pair(clock)
    frame = bytearray(app.pack(_samples()["QDD_EVENT"]))
    frame[at:at + len(patch)] = patch
    op.parse(bytes(frame))
