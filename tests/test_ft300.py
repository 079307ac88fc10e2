"""The Robotiq FT 300 driver: codec, parser, dropout states, and end to end over a pty.

Pure parts run on bytes, a fake port and a fake clock. The end-to-end tests open the
emulator's pty with pyserial; they wait with bounded timeouts and assert counts and
states, never durations.
"""

from __future__ import annotations

import math
import os
import select
import struct
import time
from collections.abc import Callable, Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.errors import ConfigError, EncodeError, QddError
from qdd_appliance.hardware.forcesample import ForceSample
from qdd_appliance.hardware.ft300 import (
    FRAME_LEN,
    FRAME_TIME_S,
    START_STREAM_COMMAND,
    STOP_STREAM_BYTES,
    Ft300,
    Ft300Error,
    StreamParser,
    Wrench,
    crc16_modbus,
    encode_stream_frame,
    open_ft300,
)
from qdd_appliance.plant.ft300_emulator import START_REPLY, EmulatorError, Ft300Emulator

START_BYTES = bytes([0x09, 0x10, 0x01, 0x9A, 0x00, 0x01, 0x02, 0x02, 0x00, 0xCD, 0xCA])


class FakeClock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class FakePort:
    """Bytes the test queues come out of read(); writes and resets are logged in order."""

    def __init__(self) -> None:
        self.rx = bytearray()
        self.log: list[tuple[str, bytes]] = []
        self.fail: OSError | None = None

    def read(self, size: int = 1) -> bytes:
        if self.fail is not None:
            raise self.fail
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    def write(self, data: bytes) -> int:
        self.log.append(("write", bytes(data)))
        return len(data)

    def reset_input_buffer(self) -> None:
        self.log.append(("reset", b""))
        self.rx.clear()


def frame(fz: float, fx: float = 0.0) -> bytes:
    return encode_stream_frame(fx, 0.0, fz, 0.0, 0.0, 0.0)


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


# --- the driver on a fake port and a fake clock ----------------------------------------


def test_start_and_stop_write_exact_bytes_after_flushing_input() -> None:
    port, clock = FakePort(), FakeClock()
    port.rx += b"stale"
    ft = Ft300(port, clock)
    ft.start_streaming()
    ft.stop_streaming()
    assert port.log == [("reset", b""), ("write", START_BYTES), ("write", b"\xff" * 50)]
    assert STOP_STREAM_BYTES == b"\xff" * 50
    assert ft.poll() == []


def test_poll_stamps_with_the_clock_and_line_time() -> None:
    port, clock = FakePort(), FakeClock(10.0)
    ft = Ft300(port, clock)
    port.rx += frame(2.0) + frame(3.0) + frame(4.0)[:4]
    clock.t = 11.0
    a, b = ft.poll()
    assert (a.t_available, b.t_available) == (11.0, 11.0)
    byte = FRAME_TIME_S / FRAME_LEN
    assert b.t_measured == pytest.approx(11.0 - FRAME_TIME_S - 4 * byte)
    assert a.t_measured == pytest.approx(11.0 - 2 * FRAME_TIME_S - 4 * byte)
    assert (a.force_n, b.force_n) == (2.0, 3.0)
    port.rx += frame(4.0)[4:]
    clock.t = 11.5
    (c,) = ft.poll()
    assert c.t_measured == pytest.approx(11.5 - FRAME_TIME_S) and c.force_n == 4.0
    assert ft.latest == c


def test_axis_sign_and_software_zero() -> None:
    port, clock = FakePort(), FakeClock()
    ft = Ft300(port, clock, axis_sign=-1)
    with pytest.raises(Ft300Error, match="no valid frame"):
        ft.zero()
    port.rx += frame(-1.5)
    assert ft.poll()[0].force_n == 1.5  # pushing into tissue reads positive
    ft.zero()
    port.rx += frame(-4.0)
    assert ft.poll()[0].force_n == pytest.approx(2.5)


@pytest.mark.parametrize(("kwargs", "key"), [
    ({"axis_sign": 0}, "ft300.axis_sign"),
    ({"axis_sign": True}, "ft300.axis_sign"),
    ({"stall_after_s": 0.0}, "ft300.stall_after_s"),
    ({"invalid_after_s": math.nan}, "ft300.invalid_after_s"),
])
def test_bad_parameters_name_the_key(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as info:
        Ft300(FakePort(), FakeClock(), **kwargs)  # type: ignore[arg-type]
    assert info.value.key == key


def test_port_errors_become_ft300_errors_naming_the_port() -> None:
    port = FakePort()
    ft = Ft300(port, FakeClock(), name="FT300 (/dev/ttyUSB7)")
    port.fail = OSError(5, "Input/output error")
    with pytest.raises(Ft300Error, match=r"ttyUSB7.*Input/output"):
        ft.poll()
    with pytest.raises(Ft300Error, match="/nonexistent/tty"):
        open_ft300("/nonexistent/tty", FakeClock())


class TestStreamState:
    """The dropout logic on a fake clock: thresholds are exact."""

    @pytest.fixture
    def rig(self) -> tuple[Ft300, FakePort, FakeClock]:
        port, clock = FakePort(), FakeClock(100.0)
        ft = Ft300(port, clock, stall_after_s=0.080, invalid_after_s=0.160)
        ft.start_streaming()
        return ft, port, clock

    def test_silence_is_stalled_at_80_ms_then_invalid_at_160_ms(
            self, rig: tuple[Ft300, FakePort, FakeClock]) -> None:
        ft, port, clock = rig
        port.rx += frame(1.0)
        clock.t = 100.5
        ft.poll()
        assert ft.stream_state(100.5) == "streaming"
        assert ft.stream_state(100.5 + 0.0795) == "streaming"
        assert ft.stream_state(100.5 + 0.0805) == "stalled"
        assert ft.stream_state(100.5 + 0.1595) == "stalled"
        assert ft.stream_state(100.5 + 0.1605) == "invalid"
        port.rx += frame(1.0)
        clock.t = 101.0
        ft.poll()
        assert ft.stream_state(101.0) == "streaming"

    def test_garbage_only_is_invalid_at_160_ms_without_stalling(
            self, rig: tuple[Ft300, FakePort, FakeClock]) -> None:
        ft, port, clock = rig
        states = []
        for k in range(1, 21):  # 16 bytes of garbage every 10 ms (+0.5 ms: no float ties)
            clock.t = 100.0005 + k * 0.010
            port.rx += bytes(range(0x30, 0x40))
            ft.poll()
            states.append(ft.stream_state(clock.t))
        assert states[:15] == ["streaming"] * 15
        assert states[15:] == ["invalid"] * 5  # from t = 100.1605 on

    def test_thresholds_are_parameters(self) -> None:
        ft = Ft300(FakePort(), FakeClock(0.0), stall_after_s=0.5, invalid_after_s=2.0)
        assert [ft.stream_state(t) for t in (0.49, 0.51, 1.99, 2.01)] == [
            "streaming", "stalled", "stalled", "invalid"]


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


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_driver_poll_of_any_bytes_raises_nothing(data: bytes) -> None:
    port, clock = FakePort(), FakeClock()
    ft = Ft300(port, clock)
    port.rx += data
    try:
        ft.feed(data)
        ft.poll()
        ft.stream_state(clock.t)
    except QddError:  # the project's own errors would be acceptable; none is expected
        pytest.fail("poll raised on arbitrary bytes")


# --- end to end over a pty -------------------------------------------------------------

WAIT_S = 3.0  # bound for every wait below; nothing asserts how long a wait took
POLL_WAIT_S = 0.05


def pump(ft: Ft300, until: Callable[[], bool], timeout: float = WAIT_S,
         sink: list[ForceSample] | None = None) -> bool:
    """Poll the driver until ``until()`` holds or the timeout passes (samples go to sink),
    waiting between polls for bytes on its port (at most POLL_WAIT_S: ``until`` may turn
    on something else than a byte, such as the emulator's counters)."""
    end = time.monotonic() + timeout
    while True:
        got = ft.poll()
        if sink is not None:
            sink += got
        if until():
            return True
        left = end - time.monotonic()
        if left <= 0.0:
            return False
        select.select([ft.port], [], [], min(left, POLL_WAIT_S))


def drain(ft: Ft300, emu: Ft300Emulator) -> None:
    """With the emulator silent, read until the driver has seen every intact frame."""
    intact = emu.counters.frames_sent - emu.counters.frames_corrupted
    assert pump(ft, lambda: ft.counters.frames_good >= intact)


@pytest.fixture
def e2e() -> Iterator[tuple[Ft300Emulator, Ft300]]:
    emu = Ft300Emulator(lambda t: 5.0 + 2.0 * math.sin(2 * math.pi * t), seed=7).start()
    ft = open_ft300(emu.port, time.monotonic)
    try:
        yield emu, ft
    finally:
        ft.close()
        emu.close()


def test_stream_runs_at_about_100_hz_with_the_values_sent(
        e2e: tuple[Ft300Emulator, Ft300]) -> None:
    emu, ft = e2e
    samples: list[ForceSample] = []
    ft.start_streaming()
    assert pump(ft, lambda: ft.counters.frames_good > 0, sink=samples)
    first = ft.counters.frames_good
    pump(ft, lambda: False, timeout=1.0, sink=samples)  # a 1 s window of real time
    assert 80 <= ft.counters.frames_good - first <= 120
    ft.stop_streaming()
    assert pump(ft, lambda: not emu.streaming, sink=samples)
    intact = emu.counters.frames_sent
    assert pump(ft, lambda: ft.counters.frames_good >= intact, sink=samples)
    assert ft.counters.frames_corrupt == 0
    got = [s.force_n for s in samples]
    sent = list(emu.sent_fz)
    assert len(got) == len(sent) == intact
    assert all(abs(g - s) <= 0.01 for g, s in zip(got, sent, strict=True))
    assert all(abs(g - 5.0) <= 2.0 + 0.01 for g in got)  # 5 + 2 sin(2 pi t)
    assert all(s.t_measured < s.t_available for s in samples)


def test_start_reply_and_stop_sequence_reach_the_sensor(
        e2e: tuple[Ft300Emulator, Ft300]) -> None:
    emu, ft = e2e
    ft.start_streaming()
    assert pump(ft, lambda: ft.counters.frames_good >= 3)
    assert emu.counters.start_commands == 1
    assert ft.counters.bytes_discarded >= len(START_REPLY)  # the FC16 echo is not a frame
    ft.stop_streaming()
    assert pump(ft, lambda: not emu.streaming)
    assert emu.counters.stop_commands == 1
    sent = emu.counters.frames_sent
    drain(ft, emu)
    assert emu.counters.frames_sent == sent  # stopped means silent
    assert ft.counters.frames_good == sent


def test_corrupt_frames_are_rejected_and_counted(e2e: tuple[Ft300Emulator, Ft300]) -> None:
    emu, ft = e2e
    emu.corrupt_fraction = 0.3
    ft.start_streaming()
    assert pump(ft, lambda: emu.counters.frames_corrupted >= 10)
    ft.stop_streaming()
    assert pump(ft, lambda: not emu.streaming)
    drain(ft, emu)
    assert ft.counters.frames_corrupt >= emu.counters.frames_corrupted
    assert ft.counters.frames_good == emu.counters.frames_sent - emu.counters.frames_corrupted
    assert ft.counters.frames_good == len(emu.sent_fz)


def test_garbage_bursts_are_skipped_with_resync(e2e: tuple[Ft300Emulator, Ft300]) -> None:
    emu, ft = e2e
    ft.start_streaming()

    def garbage_sent(at_least: int) -> Callable[[], bool]:
        return lambda: emu.counters.garbage_bytes >= at_least

    for n in (5, 37, 200):
        target = emu.counters.garbage_bytes + n
        emu.inject_garbage(n)
        assert pump(ft, garbage_sent(target))
    assert pump(ft, lambda: ft.counters.frames_good >= 20)
    emu.pause()
    drain(ft, emu)
    assert ft.counters.frames_good == len(emu.sent_fz) == emu.counters.frames_sent
    assert ft.counters.bytes_discarded >= 242 + len(START_REPLY)


def test_pause_is_stalled_then_invalid_then_streaming_again(
        e2e: tuple[Ft300Emulator, Ft300]) -> None:
    emu, ft = e2e
    ft.start_streaming()
    assert pump(ft, lambda: ft.counters.frames_good >= 5)
    assert ft.stream_state(time.monotonic()) == "streaming"
    emu.pause()
    seen: list[str] = []

    def state_is(want: str) -> Callable[[], bool]:
        def check() -> bool:
            s = ft.stream_state(time.monotonic())
            if not seen or seen[-1] != s:
                seen.append(s)
            return s == want
        return check

    assert pump(ft, state_is("stalled"))
    assert pump(ft, state_is("invalid"))
    assert seen[-2:] == ["stalled", "invalid"]
    last = ft.last_byte_time  # the driver's own stamps: the thresholds hold exactly
    assert ft.stream_state(last + 0.079) == "streaming"
    assert ft.stream_state(last + 0.080 + 0.010) == "stalled"
    assert ft.stream_state(last + 0.160 + 0.010) == "invalid"
    emu.paused = False
    assert pump(ft, state_is("streaming"))


def test_garbage_only_stream_becomes_invalid(e2e: tuple[Ft300Emulator, Ft300]) -> None:
    emu, ft = e2e
    ft.start_streaming()
    assert pump(ft, lambda: ft.counters.frames_good >= 2)
    emu.garbage_only = True
    assert pump(ft, lambda: ft.stream_state(time.monotonic()) == "invalid")
    stamp = ft.last_byte_time
    assert pump(ft, lambda: ft.last_byte_time > stamp)  # bytes still flow: not a pause


def test_emulator_shuts_down_cleanly_and_reports_thread_errors() -> None:
    emu = Ft300Emulator(lambda t: 1.0).start()
    master = emu._master
    emu.close()
    with pytest.raises(OSError):
        os.fstat(master)

    def broken(t: float) -> float:
        raise RuntimeError("plant exploded")

    emu = Ft300Emulator(broken).start()
    ft = open_ft300(emu.port, time.monotonic)
    try:
        ft.start_streaming()
        assert pump(ft, lambda: emu._thread is not None and not emu._thread.is_alive())
    finally:
        ft.close()
        with pytest.raises(EmulatorError, match="plant exploded"):
            emu.close()
