"""The plant's fault hooks, its FT300 model, thermal protection and bus loss.

Every hook of FaultHooks gets a test proving it does what it says, through the bus
and the real driver, in lockstep (1 ms ticks).
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Iterator
from dataclasses import fields

import can
import pytest

from qdd_appliance.errors import BusError, MotorFault, StatusTimeout
from qdd_appliance.plant.faults import FaultHooks
from qdd_appliance.protocol import make_current

from .plantbench import DT, FREE_MID, SERVO_ID, MakeBench, bench_factory


@pytest.fixture
def make_bench() -> Iterator[MakeBench]:
    with bench_factory(seed=3, collect_forces=True) as make:
        yield make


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


# --- force sensor ----------------------------------------------------------------------------


def test_ft300_rate_latency_quantum_and_noise(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)  # probe free, no motion: zero contact
    p = b.plant.params
    b.run(2100)
    assert b.plant.state.contact_n == 0.0 and b.plant.state.v == 0.0
    in_one_second = [s for s in b.forces if 0.5 <= s.t_measured < 1.5]
    assert 99 <= len(in_one_second) <= 101  # 100 Hz
    assert 205 <= len(b.forces) <= 209
    for s in b.forces:
        assert s.t_available == b.plant.ft300.available_at(s.t_measured)
        assert -1e-12 <= s.t_available - s.t_measured - p.ft_latency_s < (
            p.ft_usb_latency_timer_s + 1e-12)
        q = s.force_n / p.ft_quantum_n
        assert q == pytest.approx(round(q), abs=1e-6)
    values = [s.force_n for s in b.forces]
    # zero mean within 4 standard errors of the configured noise
    assert statistics.fmean(values) == pytest.approx(0.0, abs=4 * p.ft_noise_n / len(values) ** 0.5)
    assert statistics.stdev(values) == pytest.approx(p.ft_noise_n, rel=0.15)
    times = [s.t_measured for s in b.forces]
    assert all(0.0095 < t1 - t0 < 0.0105 for t0, t1 in itertools.pairwise(times))


def test_ft300_is_delivered_only_after_its_latency(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    for _ in range(300):
        b.tick()
        for s in b.plant.ft300.poll():
            b.forces.append(s)
        assert all(s.t_available <= b.clock.now() + 1e-12 for s in b.forces)
    assert b.forces


def test_ft300_measures_contact(make_bench: MakeBench) -> None:
    # a stiff power-law stop (no relaxing tissue, an ideal platform), so that the contact
    # is steady and the FT300's internal low-pass has settled on it
    b = make_bench(surface_m=0.005, tissue_stiffness=1e6, tissue_stiffening_per_m=0.0,
                   tissue_relax_fraction=0.0, platform_lead_m=0.0)
    sigma = b.plant.params.ft_noise_n
    truth: dict[int, float] = {}
    for _ in range(800):
        b.tick(1.0)
        truth[round(b.clock.now() * 1000)] = b.plant.state.contact_n
    late = [s for s in b.forces if s.t_measured > 0.5]
    assert len(late) >= 25
    diffs = [s.force_n - truth[round(s.t_measured * 1000)] for s in late]
    assert all(abs(d) < 5 * sigma for d in diffs)  # 5 sigma of the sensor noise
    assert statistics.fmean(diffs) == pytest.approx(0.0, abs=4 * sigma / len(diffs) ** 0.5)
    assert statistics.fmean(s.force_n for s in late) > 5.0


def test_ft_dropout(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(100)
    assert len(b.forces) >= 8
    b.faults.ft_dropout = True
    b.run(30)  # samples already in flight (10 ms latency) still arrive
    n = len(b.forces)
    b.run(200)
    assert len(b.forces) == n
    b.faults.ft_dropout = False
    b.run(100)
    assert len(b.forces) >= n + 8


def test_ft_spike_samples(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(100)
    n = len(b.forces)
    t_set = b.clock.now()
    b.faults.ft_spike_n = 50.0
    b.faults.ft_spike_samples = 5
    b.run(300)
    assert all(abs(s.force_n) < 1.0 for s in b.forces[n:] if s.t_measured <= t_set + 1e-6)
    new = [s.force_n for s in b.forces[n:] if s.t_measured > t_set + 1e-6]
    assert len(new) >= 25
    spiked = [f for f in new if abs(f) > 25.0]
    assert len(spiked) == 5  # exactly that many
    assert all(f == pytest.approx(50.0, abs=1.0) for f in spiked)
    assert all(abs(f) > 25.0 for f in new[:5])
    assert b.faults.ft_spike_samples == 0


def test_ft_nan_samples(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(100)
    assert not any(math.isnan(s.force_n) for s in b.forces)
    n = len(b.forces)
    t_set = b.clock.now()
    b.faults.ft_nan_samples = 4
    b.run(300)
    new = [s.force_n for s in b.forces[n:] if s.t_measured > t_set + 1e-6]
    assert sum(math.isnan(f) for f in new) == 4
    assert all(math.isnan(f) for f in new[:4])
    assert all(math.isfinite(f) for f in new[4:])


# --- clear -----------------------------------------------------------------------------------


def test_clear_restores_a_healthy_plant(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    f = b.faults
    f.drop_rx_fraction = 0.9
    f.drop_tx_fraction = 0.9
    f.reply_delay_s = 0.1
    f.silent = True
    f.silent_obeys = False
    f.error_code = 5
    f.encoder_offset_rad = 1.0
    f.encoder_glitch_frames = 10
    f.encoder_glitch_rad = 0.3
    f.ft_dropout = True
    f.ft_spike_n = 9.0
    f.ft_spike_samples = 10
    f.ft_nan_samples = 10
    f.freeze_status = True
    f.ft_gain = 0.0
    f.board_heat_c_per_s = 5.0
    changed = {fl.name for fl in fields(FaultHooks)
               if getattr(f, fl.name) != getattr(FaultHooks(), fl.name)}
    assert changed == {fl.name for fl in fields(FaultHooks)}  # every hook was set
    b.run(100, 1.0)
    assert b.statuses == [] and b.forces == []
    f.clear()
    assert f == FaultHooks()
    assert b.plant.faults is f  # cleared in place: the plant sees it
    b.run(200, 1.0)
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-3)
    st = b.motor.check(0.005)
    assert st.error_code == 0
    assert st.position_rad == pytest.approx(b.true_position_rad, abs=0.01)
    assert len(b.statuses) >= 195
    assert len(b.forces) >= 15 and all(math.isfinite(s.force_n) for s in b.forces)


# --- thermal protection ----------------------------------------------------------------------


def test_over_temperature_trips_and_cuts_current(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID, board_thermal_capacity_j_per_k=0.05,
                   winding_thermal_capacity_j_per_k=0.05)
    tripped_at = None
    for k in range(1500):
        b.tick(8.0)
        st = b.motor.last_status
        if st is not None and st.error_code:
            tripped_at = k
            break
    assert tripped_at is not None, "no over-temperature reported"
    assert tripped_at > 50  # it took heating, not an instant fault
    st = b.motor.last_status
    assert st is not None
    assert b.profile.error_name(st.error_code) == "over-temperature"
    assert b.plant.state.winding_c > 95.0
    with pytest.raises(MotorFault) as err:
        b.motor.check(0.05)
    assert err.value.error_code == st.error_code
    b.run(3, 8.0)
    assert abs(b.plant.state.current_a) < 0.05  # cut while 8 A is still commanded


def test_normal_capacity_does_not_trip(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(1500, 8.0)
    assert all(s.error_code == 0 for s in b.statuses)
    assert b.plant.state.current_a == pytest.approx(8.0, abs=1e-3)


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
