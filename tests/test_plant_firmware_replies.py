"""The emulated AK firmware's replies, through a virtual CAN bus and the real driver, in lockstep.

Query-reply and periodic status, the frames the firmware must ignore, the status
quantisation and a seeded run. Each test builds its own bench (plant + driver on a private
virtual channel) and the fixture (tests/firmwarehelp.py) shuts the buses down. One tick =
1 ms of simulated time: poll, command, advance.
"""

from __future__ import annotations

import math

import pytest

from qdd_appliance.plant.params import PlantParams
from qdd_appliance.protocol import CanFrame, MotorStatus, make_current

from .firmwarehelp import make_bench_fixture  # noqa: F401 (the make_bench fixture)
from .plantbench import DT, FREE_MID, SERVO_ID, Bench, MakeBench

# --- query-reply, periodic ----------------------------------------------------------------


def test_query_reply_one_status_per_valid_command(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    assert b.profile.status.mode == "query-reply"
    frames: list[CanFrame] = []
    for k in range(20):
        b.send(make_current(b.profile, SERVO_ID, 0.1 * (k % 3)))
        b.clock.advance(DT)
        got = b.raw_frames()
        assert len(got) == 1  # exactly one reply to each command, within the tick
        frames += got
    for f in frames:
        assert f.arbitration_id == 0x2968
        assert f.is_extended
        assert len(f.data) == 8
        status = b.motor.handle(f, b.clock.now())
        assert status is not None and status.motor_id == SERVO_ID
        assert status.error_code == 0
        assert status.temperature_c == 25.0
    assert b.motor.counters.status == 20
    assert b.plant.firmware.counters.rx_valid == 20
    assert b.plant.firmware.counters.tx == 20
    # no commands, no status
    for _ in range(100):
        b.clock.advance(DT)
    assert b.raw_frames() == []


def test_driver_decodes_status_against_truth(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(10, 0.0)
    st = b.motor.last_status
    assert st is not None
    assert b.motor.last_status_time == pytest.approx(b.clock.now())
    assert st.motor_id == SERVO_ID
    # the probe is at rest at 26 mm: output angle x / r
    assert math.degrees(st.position_rad) == pytest.approx(
        math.degrees(0.026 / PlantParams().pulley_radius_m), abs=0.051)
    assert math.degrees(st.position_rad) == pytest.approx(b.out_deg, abs=0.051)
    assert st.velocity_rad_s == 0.0
    assert abs(st.current_a) < 0.1
    assert b.motor.check(0.01) is st


def test_periodic_profile_sends_fifty_hz_without_commands(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-servo-periodic", **FREE_MID)
    assert b.profile.status.mode == "periodic"
    frames: list[CanFrame] = []
    for _ in range(1000):
        b.clock.advance(DT)
        frames += b.raw_frames()
    assert 49 <= len(frames) <= 51
    assert all(f.arbitration_id == 0x2968 and f.is_extended for f in frames)
    assert all(b.motor.handle(f, 0.0) is not None for f in frames)
    assert b.plant.firmware.counters.rx_valid == 0


def test_periodic_profile_does_not_answer_each_command(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-servo-periodic", **FREE_MID)
    frames: list[CanFrame] = []
    for _ in range(200):
        b.send(make_current(b.profile, SERVO_ID, 0.0))
        b.clock.advance(DT)
        frames += b.raw_frames()
    assert b.plant.firmware.counters.rx_valid == 200
    assert 9 <= len(frames) <= 11  # still 50 Hz, not 1 kHz


# --- frames the firmware must ignore ---------------------------------------------------------


_CURRENT_3A = bytes.fromhex("00000bb8")

FOREIGN = {
    "other motor id": CanFrame(0x169, _CURRENT_3A, True),
    "other motor garbage": CanFrame(0x969, _CURRENT_3A, True),
    "standard id": CanFrame(0x168, _CURRENT_3A, False),
}
GARBAGE = {
    "short current": CanFrame(0x168, b"\x00\x0b", True),
    "empty duty": CanFrame(0x068, b"", True),
    "short position-velocity": CanFrame(0x668, bytes(6), True),
    "unknown packet type 9": CanFrame(0x968, _CURRENT_3A, True),
    "bad origin mode": CanFrame(0x568, b"\x07", True),
    "status frame (packet type 0x29)": CanFrame(0x2968, bytes(8), True),
}


def _assert_untouched(b: Bench, x0: float) -> None:
    fw = b.plant.firmware
    assert fw.mode == "idle" and fw.value == 0.0
    assert fw.last_command_t == -math.inf
    assert fw.origin_rad == 0.0
    assert fw.counters.rx_valid == 0 and fw.counters.tx == 0
    assert b.plant.state.current_a == 0.0
    assert b.plant.state.x == x0
    assert b.raw_frames() == []


@pytest.mark.parametrize("name", sorted(FOREIGN))
def test_frames_for_others_get_no_reply_and_change_nothing(make_bench: MakeBench,
                                                           name: str) -> None:
    b = make_bench(**FREE_MID)
    x0 = b.plant.state.x
    for _ in range(20):
        b.send(FOREIGN[name])
        b.clock.advance(DT)
    _assert_untouched(b, x0)
    assert b.plant.firmware.counters.rx_invalid == 0  # not addressed to it at all
    # the bench works: a valid command right after is answered
    b.send(make_current(b.profile, SERVO_ID, 0.0))
    b.clock.advance(DT)
    assert len(b.raw_frames()) == 1


@pytest.mark.parametrize("name", sorted(GARBAGE))
def test_garbage_for_the_motor_is_counted_and_ignored(make_bench: MakeBench, name: str) -> None:
    b = make_bench(**FREE_MID)
    x0 = b.plant.state.x
    for _ in range(20):
        b.send(GARBAGE[name])
        b.clock.advance(DT)
    _assert_untouched(b, x0)
    assert b.plant.firmware.counters.rx_invalid == 20


def test_garbage_does_not_interrupt_a_running_command(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(20, 1.0)
    last = b.plant.firmware.last_command_t
    b.run(20, GARBAGE["unknown packet type 9"])
    assert b.plant.firmware.mode == "current" and b.plant.firmware.value == 1.0
    assert b.plant.firmware.last_command_t == last  # garbage does not feed the timeout
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-6)


# --- quantisation, determinism ------------------------------------------------------------------


def test_status_quantisation(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(300, lambda bench: 1.5 * math.sin(bench.clock.now() * 20.0))
    assert len(b.statuses) >= 250
    positions = set()
    for st in b.statuses:
        tenths = math.degrees(st.position_rad) / 0.1
        assert tenths == pytest.approx(round(tenths), abs=1e-6)
        hundredths = st.current_a / 0.01
        assert hundredths == pytest.approx(round(hundredths), abs=1e-6)
        positions.add(round(tenths))
    assert len(positions) > 5  # the motor moved: many distinct codes
    b.run(300, 0.0)
    rest = b.motor.last_status
    assert rest is not None
    # at rest: within half a code of the truth
    assert math.degrees(rest.position_rad) == pytest.approx(b.out_deg, abs=0.05 + 1e-9)


def _status_trace(make_bench: MakeBench, seed: int) -> list[MotorStatus]:
    b = make_bench(seed=seed, **FREE_MID)
    b.run(200, lambda bench: 1.0 if bench.clock.now() < 0.1 else -0.5)
    return b.statuses


def test_same_seed_same_run(make_bench: MakeBench) -> None:
    a, again = _status_trace(make_bench, 7), _status_trace(make_bench, 7)
    assert len(a) == 200
    assert a == again
    other = _status_trace(make_bench, 8)
    assert [s.current_a for s in other] != [s.current_a for s in a]  # the noise is seeded
