"""The Kalman force estimator: converges, tracks, survives missing and bad data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qdd_appliance.appliance.wiring import build_estimator, nominal_model
from qdd_appliance.config.app import load_config
from qdd_appliance.estimation.kalman import ForceEstimator
from qdd_appliance.estimation.motion import MotionTracker
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.protocol.profiles import load_profile

from .conftest import Bench, make_bench

CFG = load_config("configs/sim.toml")
PROF = load_profile("ak60-6-servo")
R = CFG.geometry.pulley_radius_m


def _estimator(fused: bool = True) -> ForceEstimator:
    est = build_estimator(CFG, nominal_model(CFG, PROF), PROF)
    est.fused = fused
    return est


def _press(bench: Bench, est: ForceEstimator, amps: float, seconds: float,
           feed_ft: bool = True) -> list[tuple[float, float]]:
    """Drive a constant current against tissue; return (true, estimated) contact force."""
    out = []
    sent = [0.0, 0.0]
    dt = 0.001
    for _ in range(int(seconds / dt)):
        st = bench.motor.poll()
        est.advance(sent[1], dt)
        if st is not None:
            est.update_encoder(st.position_rad * R, st.velocity_rad_s * R, dt)
        for s in bench.plant.ft300.poll():
            if feed_ft:
                est.update_force(s.force_n, s.t_measured)
        e = est.estimate(sent[0], dt)
        out.append((bench.plant.state.contact_n, e.force_n))
        bench.motor.command_current(amps)
        sent = [amps, sent[0]]
        bench.clock.advance(dt)
    return out


def _contact_bench() -> Bench:
    # probe starts 1 mm from the tissue so a steady current presses into it quickly
    return make_bench(params=PlantParams(start_position_m=0.019))


def test_converges_to_the_contact_force_with_the_ft300() -> None:
    b = _contact_bench()
    est = _estimator()
    out = np.array(_press(b, est, 0.6, 4.0))
    tail = out[-1000:]
    assert abs(tail[:, 1].mean() - tail[:, 0].mean()) < 0.3
    assert np.sqrt(np.mean((tail[:, 1] - tail[:, 0]) ** 2)) < 0.5
    assert est.healthy()


def test_sensorless_estimate_is_bounded_and_in_the_right_range() -> None:
    b = _contact_bench()
    est = _estimator(fused=False)
    out = np.array(_press(b, est, 0.6, 4.0, feed_ft=False))
    tail = out[-1000:]
    # without the FT300 the gearbox friction (a few N when stuck) bounds the error
    assert abs(tail[:, 1].mean() - tail[:, 0].mean()) < 4.5
    assert np.all(np.isfinite(out))
    assert est.healthy()


def test_missing_status_and_ft_do_not_diverge() -> None:
    b = _contact_bench()
    est = _estimator()
    _press(b, est, 0.6, 2.0)
    b.plant.faults.silent = True  # no status at all
    b.plant.faults.ft_dropout = True  # and no force samples
    _press(b, est, 0.6, 1.0)
    assert est.healthy()
    assert est.P[4, 4] < 1e4  # grows, bounded by the random-walk rate
    b.plant.faults.clear()
    out = np.array(_press(b, est, 0.6, 3.0))
    tail = out[-500:]
    assert abs(tail[:, 1].mean() - tail[:, 0].mean()) < 0.5


def test_late_samples_and_outliers() -> None:
    est = _estimator()
    est.reset(0.0, 0.02)
    for _ in range(200):  # at rest, no contact, then samples that are absurd
        est.advance(0.0, 0.001)
        est.update_encoder(0.02, 0.0, 0.001)
    before = est.estimate(0.0, 0.001).force_n
    assert est.update_force(math.nan, 0.1) is False
    assert est.update_force(500.0, 0.15) is False  # one wild sample is gated out
    assert abs(est.estimate(0.0, 0.001).force_n - before) < 0.5
    # a sample timestamped in the past is compared against the past
    assert est.update_force(before, 0.05) is True


def _tracker_rms(bandwidth_hz: float, lead: float) -> float:
    tr = MotionTracker(bandwidth_hz=bandwidth_hz, lead=lead)
    w = 2 * math.pi * 14.6 / 60
    errs = []
    for k in range(20000):
        t = k * 0.001
        v = 0.0099 * w * math.cos(w * t)
        est = tr.update(v, 0.001)
        if t > 10:
            errs.append(est - v)
    return float(np.sqrt(np.mean(np.square(errs))))


def test_motion_tracker_follows_breathing() -> None:
    amplitude = 0.0099 * 2 * math.pi * 14.6 / 60
    assert _tracker_rms(4.0, 1.0) < 0.05 * amplitude  # fast tracker with lead: close
    assert _tracker_rms(4.0, 1.0) < _tracker_rms(4.0, 0.0)  # the lead removes lag
    assert _tracker_rms(0.5, 0.0) < amplitude  # the slow default lags, but tracks


@pytest.mark.parametrize("dt", [0.001, 0.007])
def test_discretisation_is_stable_at_both_loop_rates(dt: float) -> None:
    est = _estimator()
    est.reset(0.0, 0.02)
    for _ in range(2000):
        est.advance(1.0, dt)  # 1 A into free air: speed settles, nothing blows up
        est.update_encoder(float(est.x[0, 0]), float(est.x[1, 0]), dt)
    assert est.healthy()
    assert np.all(np.abs(est.x) < 1e3)


def test_fast_sliding_needs_the_encoder_to_move() -> None:
    """Above fast_speed_m_s the contact force may move faster, but only while the encoder's
    position confirms the speed: a frozen status repeating a speed does not count."""
    est = _estimator()
    fast = est.tuning.fast_speed_m_s * 1.5
    est.reset(0.0, 0.01)
    for k in range(1, 20):  # moving for real
        est.advance(0.0, 0.001)
        est.update_encoder(0.01 + fast * k * 0.001, fast, 0.001)
    assert est._regime(fast) == 2
    est.reset(0.0, 0.01)
    for _ in range(1, 20):  # the same speed reported, the position frozen
        est.advance(0.0, 0.001)
        est.update_encoder(0.01, fast, 0.001)
    assert est._regime(fast) == 0
    assert est._regime(0.0) == 1


def test_filters_of_one_model_share_their_matrices_and_others_do_not() -> None:
    from dataclasses import replace

    from qdd_appliance.estimation.discrete import Discretiser

    a, b = _estimator(), _estimator()
    d = a.discrete
    step = d.step(1e-3, 0)
    assert b.discrete.step(1e-3, 0) is step  # computed once, by either
    a.prepare(1e-3)
    assert b.prepare(1e-3) == 0  # a's matrices serve b's loop too
    other = Discretiser(d.model, d.belt, replace(d.tuning, contact_force_rate_n=4.0),
                        fused=d.fused)
    mine = other.step(1e-3, 0)
    assert mine is not step and mine.q_fc != step.q_fc
    assert not step.f.flags.writeable  # shared, so read-only
