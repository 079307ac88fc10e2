"""The Robotiq FT 300 driver end to end over a pty against the emulator.

The tests open the emulator's pty with pyserial; they wait with bounded timeouts and
assert counts and states, never durations.
"""

from __future__ import annotations

import math
import os
import select
import time
from collections.abc import Callable, Iterator

import pytest

from qdd_appliance.hardware.forcesample import ForceSample
from qdd_appliance.hardware.ft300 import Ft300, open_ft300
from qdd_appliance.plant.ft300_emulator import START_REPLY, EmulatorError, Ft300Emulator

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
