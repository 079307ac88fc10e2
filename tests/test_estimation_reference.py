"""The control path's numpy filter against filterpy's KalmanFilter, on the same data."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from qdd_appliance.appliance.wiring import nominal_model
from qdd_appliance.estimation.kalman import ForceEstimator
from qdd_appliance.estimation.reference import ReferenceEstimator
from qdd_appliance.plant.params import PlantParams

from .conftest import make_bench
from .test_estimation import CFG, PROF, R


def _pair(fused: bool) -> tuple[ForceEstimator, ForceEstimator]:
    m = nominal_model(CFG, PROF)
    kw = dict(belt_stiffness_n_per_m=CFG.model.belt_stiffness_n_per_m,
              belt_damping_n_s_per_m=CFG.model.belt_damping_n_s_per_m,
              current_tau_s=PROF.motor.current_loop_tau_s,
              speed_filter_tau_s=PROF.status.speed_filter_tau_s, fused=fused)
    return ForceEstimator(m, **kw), ReferenceEstimator(m, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("fused", [True, False])
def test_the_numpy_filter_and_filterpy_give_the_same_estimates(fused: bool) -> None:
    """Contact, a varying current (sticking, sliding, fast sliding), FT300 samples with
    their lag, a stall of two periods: every estimate agrees to rounding."""
    bench = make_bench(params=PlantParams(start_position_m=0.019))
    fast, ref = _pair(fused)
    sent = [0.0, 0.0]
    worst = {"force": 0.0, "position": 0.0, "var": 0.0}
    try:
        for k in range(3000):
            dt = 0.002 if k % 500 == 499 else 0.001
            amps = 0.6 + 0.3 * math.sin(k * 0.003) + 0.5 * math.sin(k * 0.05)
            st = bench.motor.poll()
            for e in (fast, ref):
                e.advance(sent[1], dt)
            if st is not None:
                for e in (fast, ref):
                    e.update_encoder(st.position_rad * R, st.velocity_rad_s * R, dt)
            for s in bench.plant.ft300.poll():
                assert fast.update_force(s.force_n, s.t_measured) == ref.update_force(
                    s.force_n, s.t_measured)
            a, b = fast.estimate(sent[0], dt), ref.estimate(sent[0], dt)
            worst["force"] = max(worst["force"], abs(a.force_n - b.force_n))
            worst["position"] = max(worst["position"], abs(a.position_m - b.position_m))
            worst["var"] = max(worst["var"], abs(a.force_var - b.force_var) / b.force_var)
            bench.motor.command_current(amps)
            sent = [amps, sent[0]]
            bench.clock.advance(dt)
    finally:
        bench.close()
    assert fast.healthy() and ref.healthy()
    assert worst["force"] < 1e-9  # newtons
    assert worst["position"] < 1e-12  # metres
    assert worst["var"] < 1e-9  # relative
    assert np.allclose(fast.P, ref.P, rtol=1e-9, atol=1e-15)


def test_the_split_phase_is_the_inline_filter_one_tick_later() -> None:
    """The loop's split phase (the covariance and the FT300 samples after the command,
    estimation/kalman.py) against the same filter updated in line: once ``finish`` has
    run, state and covariance are the inline filter's, stalls included; only the FT300
    samples reach the estimate one tick later."""
    bench = make_bench(params=PlantParams(start_position_m=0.019))
    split, inline = _pair(True)[0], _pair(True)[0]
    split.split_phase(0.001)
    sent = [0.0, 0.0]
    before: list[object] = []
    worst_x = worst_p = worst_est = 0.0
    fused = prepared = 0
    try:
        for k in range(3000):
            dt = 0.003 if k % 700 == 699 else 0.001  # a stall now and then
            amps = 0.6 + 0.3 * math.sin(k * 0.003) + 0.5 * math.sin(k * 0.05)
            st = bench.motor.poll()
            samples = bench.plant.ft300.poll()
            estimates = []
            for e in (split, inline):
                e.advance(sent[1], dt)
                if st is not None:
                    e.update_encoder(st.position_rad * R, st.velocity_rad_s * R, dt)
                for s in samples:
                    fused += e.update_force(s.force_n, s.t_measured)
                estimates.append(e.estimate(sent[0], dt))
            prepared += split._fast
            if not samples and not before:  # both have fused the same samples by now
                a, b = estimates
                worst_est = max(worst_est, abs(a.force_n - b.force_n),
                                1e3 * abs(a.position_m - b.position_m),
                                abs(a.friction_residual_n - b.friction_residual_n))
            before = samples
            bench.motor.command_current(amps)
            split.finish(sent[0], amps)
            worst_x = max(worst_x, float(np.abs(split.x - inline.x).max()))
            worst_p = max(worst_p, float(np.abs(split.P - inline.P).max()))
            sent = [amps, sent[0]]
            bench.clock.advance(dt)
    finally:
        bench.close()
    assert fused > 400  # FT300 samples were fused (both filters count)
    assert prepared > 2500  # most ticks ran on the prepared prediction and projection
    assert split.healthy()
    assert worst_x < 1e-9 and worst_p < 1e-9 and worst_est < 1e-9


def test_the_control_path_does_not_load_filterpy() -> None:
    """filterpy (and with it scipy.stats) is imported only by the reference."""
    code = ("import sys, qdd_appliance.appliance.core, qdd_appliance.estimation.kalman; "
            "print('filterpy' in sys.modules, 'scipy.stats' in sys.modules)")
    import subprocess
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]
