"""The plant's CAN fault hooks and bus loss.

Every CAN hook of FaultHooks gets a test proving it does what it says, through the bus
and the real driver, in lockstep (1 ms ticks; the bench fixture: tests/faultshelp.py).
"""

from __future__ import annotations

import math

import can
import pytest

from qdd_appliance.errors import BusError, MotorFault, StatusTimeout
from qdd_appliance.protocol import make_current

from .faultshelp import make_bench_fixture  # noqa: F401 (the make_bench fixture)
from .plantbench import DT, FREE_MID, SERVO_ID, MakeBench


def _binomial_band(n: int, p: float, sigmas: float = 4.0) -> tuple[float, float]:
    sd = math.sqrt(n * p * (1 - p))
    return n * p - sigmas * sd, n * p + sigmas * sd


# --- CAN faults --------------------------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.5, 0.2])
def test_drop_rx_fraction(make_bench: MakeBench, fraction: float) -> None:
    b = make_bench(**FREE_MID)
    b.faults.drop_rx_fraction = fraction
    b.run(1000, 0.0)
    c = b.plant.firmware.counters
    lo, hi = _binomial_band(1000, fraction)
    assert lo <= c.rx_dropped <= hi
    assert c.rx_valid + c.rx_dropped == 1000
    assert b.motor.counters.sent == 1000
    assert b.motor.counters.status == c.rx_valid  # an unseen command gets no reply


def test_drop_rx_everything_means_no_command_takes_effect(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.faults.drop_rx_fraction = 1.0
    b.run(50, 2.0)
    assert b.plant.firmware.counters.rx_dropped == 50
    assert b.plant.state.current_a == 0.0
    assert b.statuses == []


def test_drop_tx_fraction(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.faults.drop_tx_fraction = 0.5
    b.run(1000, 0.5)
    c = b.plant.firmware.counters
    lo, hi = _binomial_band(1000, 0.5)
    assert c.rx_valid == 1000  # every command seen ...
    assert lo <= c.tx_dropped <= hi  # ... about half the replies lost
    assert c.tx + c.tx_dropped == 1000
    assert b.motor.counters.status == c.tx
    assert b.plant.state.current_a == pytest.approx(0.5, abs=1e-3)  # and it obeys


@pytest.mark.parametrize("delay_s", [0.0, 0.005])
def test_reply_delay(make_bench: MakeBench, delay_s: float) -> None:
    b = make_bench(**FREE_MID)
    b.faults.reply_delay_s = delay_s
    b.run(3)
    t0 = b.clock.now()
    b.motor.send(make_current(b.profile, SERVO_ID, 0.0))
    for _ in range(20):
        b.clock.advance(DT)
        if b.motor.poll() is not None:
            break
    assert b.motor.last_status_time is not None
    lag = b.motor.last_status_time - t0
    if delay_s:
        assert lag >= delay_s
        assert lag <= delay_s + 0.002
    else:
        assert lag == pytest.approx(DT)  # the next tick


def test_reply_delay_makes_the_status_lag(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.faults.reply_delay_s = 0.005
    b.run(200, 0.0)
    # one command a tick: the replies of the last five ticks are still on their way
    assert b.motor.counters.status == 195
    assert b.motor.status_age() == 0.0  # (the driver only sees that a status came in)
    b.run(10)
    assert b.motor.counters.status == 200  # they all arrive, none is lost


def test_silent_motor_obeys_but_answers_nothing(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(20, 0.0)
    assert b.motor.check(0.05).error_code == 0
    n = b.motor.counters.status
    b.faults.silent = True
    assert b.faults.silent_obeys
    b.run(100, 1.0)
    assert b.motor.counters.status == n  # no status frames at all
    assert b.raw_frames() == []
    assert b.motor.status_age() == pytest.approx(0.100, abs=0.0015)
    b.run(20, 1.0)
    assert b.motor.status_age() == pytest.approx(0.120, abs=0.0015)  # it grows
    with pytest.raises(StatusTimeout):
        b.motor.check(0.05)
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-3)  # still obeyed
    assert b.plant.firmware.counters.rx_valid == 140


def test_silent_motor_that_does_not_obey(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.faults.silent = True
    b.faults.silent_obeys = False
    b.run(100, 2.0)
    assert b.statuses == []
    assert b.motor.status_age() == math.inf
    with pytest.raises(StatusTimeout):
        b.motor.check(0.05)
    assert b.plant.state.current_a == 0.0
    assert b.plant.firmware.counters.rx_valid == 0
    b.faults.clear()
    b.run(10, 2.0)
    assert b.plant.state.current_a == pytest.approx(2.0, abs=1e-3)


def test_silent_periodic_motor_sends_nothing(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-servo-periodic", **FREE_MID)
    b.faults.silent = True
    b.run(300)
    assert b.statuses == []
    b.faults.silent = False
    b.run(100)
    assert 4 <= len(b.statuses) <= 6


def test_forced_error_code_cuts_current(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(20, 3.0)
    assert b.plant.state.current_a == pytest.approx(3.0, abs=1e-3)
    b.faults.error_code = 2
    b.run(20, 3.0)
    st = b.motor.last_status
    assert st is not None and st.error_code == 2
    with pytest.raises(MotorFault) as err:
        b.motor.check(0.05)
    assert err.value.error_code == 2
    assert err.value.name == "over-current"
    assert abs(b.plant.state.current_a) < 1e-6  # cut although 3 A is commanded
    b.faults.clear()
    b.run(20, 3.0)
    assert b.motor.check(0.05).error_code == 0
    assert b.plant.state.current_a == pytest.approx(3.0, abs=1e-3)


def test_encoder_offset_shifts_reported_position_while_set(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    quantum = math.radians(0.1)
    b.run(10, 0.0)
    truth = b.true_position_rad
    assert b.statuses[-1].position_rad == pytest.approx(truth, abs=quantum)
    b.faults.encoder_offset_rad = 0.5
    b.run(10, 0.0)
    assert all(s.position_rad == pytest.approx(truth + 0.5, abs=quantum)
               for s in b.statuses[-9:])
    assert b.true_position_rad == truth  # only the report moved
    b.faults.encoder_offset_rad = 0.0
    b.run(10, 0.0)
    assert all(s.position_rad == pytest.approx(truth, abs=quantum) for s in b.statuses[-9:])


def test_encoder_glitch_frames(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(10, 0.0)
    truth = b.true_position_rad
    n = len(b.statuses)
    b.faults.encoder_glitch_frames = 3
    b.run(20, 0.0)
    errors = [s.position_rad - truth for s in b.statuses[n:]]
    assert len(errors) == 20
    glitched = [e for e in errors if abs(e) > 1.0]
    assert len(glitched) == 3  # exactly that many frames
    assert all(abs(e) > 1.0 for e in errors[:3])  # the next ones
    assert all(abs(abs(e) - b.faults.encoder_glitch_rad) < math.radians(0.1) for e in glitched)
    assert all(abs(e) < math.radians(0.1) for e in errors[3:])  # then back
    assert b.faults.encoder_glitch_frames == 0


def test_freeze_status_repeats_payloads_while_the_motor_moves(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(5, 0.0)
    b.raw_frames()
    b.faults.freeze_status = True
    x0 = b.plant.state.x
    payloads = set()
    for _ in range(100):
        b.motor.send(make_current(b.profile, SERVO_ID, 1.5))
        b.clock.advance(DT)
        for f in b.raw_frames():
            payloads.add(f.data)
    assert b.plant.firmware.counters.tx == 105
    assert len(payloads) == 1  # identical status payloads ...
    assert b.plant.state.x > x0 + 2e-3  # ... while the probe moved millimetres
    b.faults.freeze_status = False
    b.run(20, 1.5)
    assert len({(s.position_rad, s.current_a) for s in b.statuses}) > 10


# --- bus loss --------------------------------------------------------------------------------


def test_bus_loss_raises_bus_error_and_plant_times_out(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(20, 1.0)
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-3)
    t_lost = b.clock.now()
    b.host_bus.shutdown()
    with pytest.raises(BusError) as err:
        b.motor.command_current(1.0)
    assert not isinstance(err.value, can.CanError)
    assert isinstance(err.value.__cause__, can.CanError | OSError | ValueError)
    with pytest.raises(BusError):
        b.motor.poll()
    assert b.motor.safe_zero() is False
    # the plant still advances, and stops by itself after its command timeout
    while b.clock.now() < t_lost + 0.95:
        b.clock.advance(DT)
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-3)
    while b.clock.now() < t_lost + 1.01:
        b.clock.advance(DT)
    assert abs(b.plant.state.current_a) < 0.01
    assert b.plant.firmware.counters.timeouts == 1
