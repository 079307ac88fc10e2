"""The Robotiq FT 300 driver's pure parts on bytes: the codec and the stream parser, with
property tests of the parser on arbitrary chunks.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.errors import EncodeError
from qdd_appliance.hardware.ft300 import (
    FRAME_LEN,
    START_STREAM_COMMAND,
    StreamParser,
    Wrench,
    crc16_modbus,
    encode_stream_frame,
)

from .ft300help import START_BYTES, frame

# --- codec ----------------------------------------------------------------------------


def test_start_command_crc_is_the_documented_cd_ca() -> None:
    assert START_STREAM_COMMAND == START_BYTES
    assert crc16_modbus(START_BYTES[:9]) == 0xCACD
    assert crc16_modbus(START_BYTES[:9]).to_bytes(2, "little") == b"\xcd\xca"


def test_crc16_modbus_check_value() -> None:
    assert crc16_modbus(b"123456789") == 0x4B37  # the CRC-16/MODBUS catalogue check value
    assert crc16_modbus(b"") == 0xFFFF


def test_stream_frame_layout_is_little_endian_with_lsb_first_crc() -> None:
    f = encode_stream_frame(1.0, -1.0, 5.0, 0.1, -0.001, 0.0)
    assert len(f) == FRAME_LEN
    assert f[:14] == bytes.fromhex("204E 6400 9CFF F401 6400 FFFF 0000")
    assert f[14:] == crc16_modbus(f[:14]).to_bytes(2, "little")
    assert StreamParser().feed(f)[0][0] == Wrench(1.0, -1.0, 5.0, 0.1, -0.001, 0.0)


def test_encode_saturates_and_refuses_non_finite() -> None:
    f = frame(1000.0, fx=-1000.0)
    assert struct.unpack_from("<6h", f, 2)[:3] == (-32768, 0, 32767)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(EncodeError, match="fz"):
            frame(bad)


# --- parser ---------------------------------------------------------------------------


def test_garbage_is_skipped_and_counted() -> None:
    p = StreamParser()
    garbage = bytes(range(0x21, 0x60))  # no 0x20: nothing here can start a header
    out = p.feed(garbage + frame(5.0) + garbage + frame(-2.5))
    assert [w.fz for w, _ in out] == [5.0, -2.5]
    assert p.counters.bytes_discarded == 2 * len(garbage)
    assert (p.counters.frames_good, p.counters.frames_corrupt) == (2, 0)


def test_false_header_in_garbage_does_not_eat_the_real_frame() -> None:
    p = StreamParser()
    out = p.feed(b"\x20\x4e\x01\x02\x03" + frame(3.0) + frame(4.0))
    assert [w.fz for w, _ in out] == [3.0, 4.0]
    assert p.counters.frames_corrupt == 1
    assert p.counters.bytes_discarded == 5


@pytest.mark.parametrize("pos", range(2, FRAME_LEN))
def test_every_single_byte_corruption_is_rejected(pos: int) -> None:
    bad = bytearray(frame(5.0))
    bad[pos] ^= 0x5A
    p = StreamParser()
    out = p.feed(bytes(bad) + frame(6.0))
    assert [w.fz for w, _ in out] == [6.0]
    assert p.counters.frames_corrupt >= 1
    assert p.counters.bytes_discarded == FRAME_LEN


def test_frames_split_across_feeds_and_byte_by_byte() -> None:
    data = b"\x00\x20" + frame(1.25) + frame(-7.5) + b"\x20"
    p = StreamParser()
    got = [w.fz for i in range(len(data)) for w, _ in p.feed(data[i:i + 1])]
    assert got == [1.25, -7.5]
    assert p.pending == 1  # the trailing 0x20 may begin a header
    assert p.counters.bytes_discarded == 2


# --- property tests -------------------------------------------------------------------

_FRAMES = st.builds(frame, st.floats(-327.68, 327.67, allow_nan=False))
_CHUNKS = st.lists(st.one_of(st.binary(max_size=40), _FRAMES), max_size=30)


@settings(max_examples=400, deadline=None)
@given(_CHUNKS, st.data())
def test_feed_never_raises_and_yields_only_crc_valid_frames(chunks: list[bytes],
                                                            data: st.DataObject) -> None:
    stream = b"".join(chunks)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    parser = StreamParser()
    got: list[tuple[Wrench, int]] = []
    for lo, hi in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += parser.feed(stream[lo:hi])
    for wrench, end in got:
        raw = stream[end - FRAME_LEN:end]
        assert raw[:2] == b"\x20\x4e"
        assert crc16_modbus(raw[:14]) == int.from_bytes(raw[14:], "little")
        again = encode_stream_frame(wrench.fx, wrench.fy, wrench.fz, wrench.mx, wrench.my,
                                    wrench.mz)
        assert again == raw
    c = parser.counters
    assert c.bytes_discarded + FRAME_LEN * c.frames_good + parser.pending == len(stream)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=30).map(lambda b: b.replace(b"\x20", b"")),
                          st.floats(-327.68, 327.67, allow_nan=False)), max_size=20))
def test_every_frame_between_garbage_is_recovered(parts: list[tuple[bytes, float]]) -> None:
    parser = StreamParser()
    out = parser.feed(b"".join(g + frame(fz) for g, fz in parts))
    assert [w.fz for w, _ in out] == [round(fz * 100) / 100 for _, fz in parts]
    assert parser.counters.frames_corrupt == 0
