"""Controllers with plain values: anti-windup, clamping, bumpless transfer; and a short
lockstep closed loop that holds force."""

from __future__ import annotations

import math

import pytest

from qdd_appliance.appliance.wiring import nominal_model
from qdd_appliance.bench.trial import Case, run_trial
from qdd_appliance.config.app import load_config
from qdd_appliance.control.dither import Dither
from qdd_appliance.control.model_informed import DEFAULT_GAINS, ModelInformed, scheduled
from qdd_appliance.control.paper import PAPER_GAINS, PaperPid, paper_gains
from qdd_appliance.control.pid import ForcePid, PidGains
from qdd_appliance.estimation.kalman import Estimate
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.protocol.profiles import load_profile


def est(force: float, measured: float | None = None, v: float = 0.0) -> Estimate:
    return Estimate(t=0.0, force_n=force, force_var=0.01, position_m=0.03, position_var=1e-8,
                    velocity_m_s=v, belt_force_n=force, measured_force_n=force if measured is
                    None else measured, measured_force_t=0.0, ft_rejected=0,
                    friction_residual_n=0.0, surface_velocity_m_s=v)


def test_paper_gain_schedule_is_as_published() -> None:
    assert paper_gains(2.5) == (0.629, 8.85, 0.015)
    assert paper_gains(5.0) == (0.529, 12.85, 0.015)
    assert paper_gains(10.0) == (0.429, 8.85, 0.015)
    assert paper_gains(15.0) == (0.429, 8.85, 0.015)
    assert len(PAPER_GAINS) == 4
    sudden = PaperPid.for_target(5.0, 6.0, sudden=True)
    assert (sudden.kp, sudden.ki, sudden.kd) == (0.26, 2.39, 0.01)


def test_paper_pid_is_a_plain_positional_pid() -> None:
    pid = PaperPid(0.5, 10.0, 0.01, limit=100.0)
    out1 = pid.step(5.0, est(4.0), 0.007)
    assert out1 == pytest.approx(0.5 * 1.0 + 10.0 * 0.007 + 0.0)
    out2 = pid.step(5.0, est(4.5), 0.007)
    assert out2 == pytest.approx(0.5 * 0.5 + 10.0 * (0.007 + 0.0035) + 0.01 * (-0.5 / 0.007))


def test_pid_output_is_clamped_and_integrator_does_not_wind_up() -> None:
    pid = ForcePid(PidGains(0.5, 20.0, 0.0), limit=2.0, setpoint_rate_n_s=1e9)
    for _ in range(5000):  # 5 s saturated far from the setpoint
        out = pid.step(15.0, est(0.0), 0.001)
        assert abs(out) <= 2.0
    assert out == 2.0
    # the moment the error reverses, the output leaves the limit at once (no wind-up)
    out = pid.step(15.0, est(16.0), 0.001)
    assert out < 2.0 - 0.4


def test_pid_bumpless_start_and_gain_change() -> None:
    pid = ForcePid(PidGains(0.5, 10.0, 0.0), limit=6.0)
    pid.start(1.234, 5.0, est(3.0))
    first = pid.step(5.0, est(3.0), 0.001)
    assert first == pytest.approx(1.234, abs=0.05)  # the setpoint ramps from where we are
    for _ in range(100):
        out = pid.step(5.0, est(4.0), 0.001)
    pid.set_gains(PidGains(2.0, 10.0, 0.0))
    after = pid.step(5.0, est(4.0), 0.001)
    assert after == pytest.approx(out, abs=0.05)


def test_setpoint_ramp_limit() -> None:
    pid = ForcePid(PidGains(0.0, 0.0, 0.0), limit=6.0, setpoint_rate_n_s=10.0)
    pid.start(0.0, 5.0, est(0.0))
    for _ in range(100):  # 0.1 s at 10 N/s: the working setpoint has moved 1 N
        pid.step(15.0, est(0.0), 0.001)
    assert pid.working_setpoint_n == pytest.approx(1.0, abs=0.011)


def test_derivative_is_on_the_measurement_not_the_setpoint() -> None:
    pid = ForcePid(PidGains(0.0, 0.0, 1.0), limit=100.0, setpoint_rate_n_s=1e9)
    pid.start(0.0, 5.0, est(5.0))
    assert pid.step(10.0, est(5.0), 0.001) == pytest.approx(0.0)  # setpoint jump: no kick


def test_model_informed_feedforward_and_limit() -> None:
    cfg = load_config("configs/sim.toml")
    model = nominal_model(cfg, load_profile("ak60-6-servo"))
    ctl = ModelInformed.default(model, limit=6.0, force_n=5.0)
    ff = ctl.feedforward(5.0, est(5.0, v=0.0))
    assert ff == pytest.approx((5.0 - model.gravity_n) / model.force_per_amp, rel=1e-3)
    moving = ctl.feedforward(5.0, est(5.0, v=0.01))
    assert moving > ff  # the damping the surface motion costs is fed forward
    ctl.start(0.0, 5.0, est(0.0))
    for _ in range(3000):
        assert abs(ctl.step(19.0, est(0.0), 0.001)) <= 6.0
    with pytest.raises(AttributeError):
        ctl.nonexistent = 1  # type: ignore[attr-defined]


@pytest.mark.parametrize("controller", ["paper", "pid", "model"])
def test_short_lockstep_closed_loop_holds_force(controller: str) -> None:
    cfg = load_config("configs/sim.toml")
    prof = load_profile(cfg.motor.profile)
    rate = 142.8 if controller == "paper" else 1000.0
    r = run_trial(cfg, prof, Case("static", 5.0, controller, "fused", rate, 1, PlantParams()))
    assert r.exit_reason == "duration reached"
    assert abs(r.true.mean_n - 5.0) < 0.3
    assert r.true.rmse_n < 0.8
    assert not math.isnan(r.estimator_rmse_n)


def test_dither_is_a_sine_of_the_time_passed_in() -> None:
    d = Dither(3.0, 100.0)
    assert d.active and d.at(0.0) == 0.0
    assert d.at(0.0025) == pytest.approx(3.0)  # a quarter period
    assert d.at(0.0075) == pytest.approx(-3.0)
    assert d.at(1.0025) == pytest.approx(d.at(0.0025))
    off = Dither(0.0, 100.0)
    assert not off.active and off.at(0.0025) == 0.0


def test_dither_makes_the_sensorless_estimate_track_under_breathing() -> None:
    """Without the FT300 the gearbox sticks at each reversal of the breathing and the
    estimate is blind; the dither keeps it sliding (docs/benchmarks.md: 2.4 N -> 0.2-0.4 N).
    The dithered figure on one seed spreads with the last bits of the arithmetic (the
    stick-slip trajectory is chaotic): the numpy filter and the filterpy reference, equal
    to 1e-14 N step by step, give 0.43 and 0.19 N here; hence 0.5, not 0.4."""
    prof = load_profile("ak60-6-servo")
    case = Case("breathing", 5.0, "model", "sensorless", 1000.0, 1, PlantParams())
    dithered = run_trial(load_config("configs/sim.toml"), prof, case)
    plain = run_trial(load_config("configs/sim.toml",
                                  overrides=["control.sensorless_dither_a=0"]), prof, case)
    assert dithered.exit_reason == "duration reached"
    assert dithered.estimator_rmse_n < 0.5
    assert dithered.true.rmse_n < 0.5
    # undithered, the estimate is blind while stuck: far worse, or the loop trips
    assert (plain.exit_reason != "duration reached"
            or plain.estimator_rmse_n > 3 * dithered.estimator_rmse_n)


def test_model_gains_follow_the_tissue_schedule_and_the_setpoint() -> None:
    g = DEFAULT_GAINS
    assert scheduled(g, 5.0) == g and scheduled(g, 2.5) == g  # noise-limited below 5 N
    at15 = scheduled(g, 15.0)
    f = (5.0 / 15.0) ** (1.0 / 3.0)  # tissue stiffens as F^(1/3): constant crossover
    assert (at15.kp, at15.ki, at15.kd) == pytest.approx((g.kp * f, g.ki * f, g.kd * f))
    model = nominal_model(load_config("configs/sim.toml"), load_profile("ak60-6-servo"))
    ctl = ModelInformed.default(model, limit=6.0, force_n=15.0)
    assert ctl.pid.gains == at15
    ctl.retarget(5.0)  # a new setpoint moves along the schedule, bumplessly
    assert ctl.pid.next_gains == g
    own = ModelInformed.default(model, limit=6.0, force_n=15.0, gains=PidGains(1, 2, 0))
    own.retarget(5.0)  # the operator's own gains stay
    assert own.pid.gains == PidGains(1, 2, 0) == own.pid.next_gains


def test_model_feedforward_surface_speed_is_bounded() -> None:
    model = nominal_model(load_config("configs/sim.toml"), load_profile("ak60-6-servo"))
    ctl = ModelInformed.default(model, limit=10.0, force_n=5.0)
    ctl.surface_speed_cap_m_s = 0.2
    assert ctl.feedforward(5.0, est(5.0, v=0.5)) == pytest.approx(
        ctl.feedforward(5.0, est(5.0, v=0.2)))
    assert ctl.feedforward(5.0, est(5.0, v=-0.5)) == pytest.approx(
        ctl.feedforward(5.0, est(5.0, v=-0.2)))
    assert ctl.feedforward(5.0, est(5.0, v=0.1)) < ctl.feedforward(5.0, est(5.0, v=0.2))
