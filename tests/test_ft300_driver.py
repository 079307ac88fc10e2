"""The Robotiq FT 300 driver on a fake port and a fake clock: start and stop, polling,
axes and zero, parameters, port errors and the dropout states.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.errors import ConfigError, QddError
from qdd_appliance.hardware.ft300 import (
    FRAME_LEN,
    FRAME_TIME_S,
    STOP_STREAM_BYTES,
    Ft300,
    Ft300Error,
    open_ft300,
)

from .ft300help import START_BYTES, frame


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


# --- property test -------------------------------------------------------------------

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
