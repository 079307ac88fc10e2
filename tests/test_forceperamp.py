"""The static force per amp (qdd_appliance.calibration.forceperamp): its slope against the plant's
true N K_t / r, the K_t it gives the model, and its guards, in lockstep on the virtual
plant through the real driver; then ``qdd calibrate force-per-amp --lockstep`` (the real-time
run through the motor's driver and a real FT300 driver is tests/test_calibration_device.py's)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from qdd_appliance.appliance.wiring import nominal_model
from qdd_appliance.calibration.characterize import RIGID_STOP
from qdd_appliance.calibration.forceperamp import StepPlan, check_plan, fit_force_per_amp, run_steps
from qdd_appliance.config.app import load_config
from qdd_appliance.errors import CalibrationError, ConfigError, MotorError
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.protocol.profiles import load_profile

from .clirun import Ran, qdd
from .plantbench import Bench, bench_factory

ROOT = Path(__file__).resolve().parents[1]
R = PlantParams().pulley_radius_m
KF = 6 * 0.078 / R  # N K_t / r with the profile's K_t
BELT = 2013.8
PLAN = StepPlan(hold_s=1.5)  # shorter holds than the CLI's: the lockstep plant is quiet
#: the probe horizontal, a rigid stop 0.5 mm ahead
BLOCKED = {**RIGID_STOP, "probe_angle_deg": 90.0, "start_position_m": 0.0295}


@pytest.fixture
def make() -> Iterator[Callable[..., Bench]]:
    with bench_factory(seed=1, collect_forces=False) as bench:
        yield lambda **params: bench(**{**BLOCKED, **params})


def _steps(b: Bench, plan: StepPlan = PLAN, *, force_limit_n: float = 15.0,
           stop: Callable[[], bool] = lambda: False) -> list:  # type: ignore[type-arg]
    return run_steps(b.motor, b.plant.ft300, b.clock, plan, radius_m=R,
                     force_limit_n=force_limit_n, force_per_amp_n=KF,
                     belt_stiffness_n_per_m=BELT, stop=stop)


# a motor off the nominal either side: the nominal one's slope, by the same run_steps, is
# tests/test_cli.py's plant characterize (within 2 % of N K_t / r)
@pytest.mark.parametrize("kt_scale", [1.1, 0.9])
def test_the_slope_is_the_plants_force_per_amp(make: Callable[..., Bench],
                                               kt_scale: float) -> None:
    b = make(torque_constant_nm_per_a=0.078 * kt_scale)
    fit = fit_force_per_amp(_steps(b))
    truth = b.plant.params.force_per_amp
    assert fit.force_per_amp_n_per_a == pytest.approx(truth, rel=0.02)
    assert [a for a, _, _ in fit.steps] == list(PLAN.levels_a)
    assert all(n >= 50 for _, _, n in fit.steps)  # ~100 Hz over the steady part
    b.assert_ends_at_zero()


def test_the_measured_kt_in_the_config_is_what_the_model_believes(tmp_path: Path) -> None:
    profile = load_profile("ak60-6-servo")
    base = load_config(ROOT / "configs/sim.toml")
    assert nominal_model(base, profile).force_per_amp == pytest.approx(KF)  # 0: the profile's
    cfg_file = tmp_path / "device.toml"
    cfg_file.write_text((ROOT / "configs/sim.toml").read_text() + "\n")
    cfg = load_config(cfg_file, overrides=["model.torque_constant_nm_per_a=0.0858"])
    assert nominal_model(cfg, profile).force_per_amp == pytest.approx(KF * 1.1)
    with pytest.raises(ConfigError, match="torque_constant_nm_per_a"):
        load_config(cfg_file, overrides=["model.torque_constant_nm_per_a=-0.01"])


def test_a_probe_that_is_not_on_a_stop_is_refused(make: Callable[..., Bench]) -> None:
    b = make(surface_m=10.0, start_position_m=0.010)  # nothing ahead: it moves
    with pytest.raises(CalibrationError, match="not on a rigid stop"):
        _steps(b)
    assert b.plant.state.x < 0.010 + 0.003 + 0.012 + 0.001  # caught within the guard
    b.assert_ends_at_zero()


def test_a_silent_ft300_stops_it(make: Callable[..., Bench]) -> None:
    b = make()
    b.faults.ft_dropout = True
    with pytest.raises(CalibrationError, match="no FT300 sample for"):
        _steps(b)
    b.assert_ends_at_zero()


def test_a_force_at_the_limit_stops_it(make: Callable[..., Bench]) -> None:
    # a motor 50 % stronger than believed: the plan passed (11.6 N < 12), the force did not
    b = make(torque_constant_nm_per_a=0.078 * 1.5)
    check_plan(PLAN, force_per_amp_n=KF, force_limit_n=12.0)
    pressed: list[float] = []

    def watch() -> bool:
        pressed.append(b.plant.state.contact_n)
        return False

    with pytest.raises(CalibrationError, match="at or above the force limit 12 N"):
        _steps(b, force_limit_n=12.0, stop=watch)
    assert max(pressed) < 12.0 + 1.5  # the FT300's noise and 10 ms latency, no more
    b.assert_ends_at_zero()


def test_a_signal_stops_it(make: Callable[..., Bench]) -> None:
    b = make()
    n = [0]

    def stop() -> bool:
        n[0] += 1
        return n[0] > 3000

    with pytest.raises(CalibrationError, match="stopped by a signal"):
        _steps(b, stop=stop)
    b.assert_ends_at_zero()


def test_a_reversed_ft300_axis_is_named(make: Callable[..., Bench]) -> None:
    b = make()
    b.faults.ft_gain = -1.0
    with pytest.raises(CalibrationError, match="axis_sign"):
        fit_force_per_amp(_steps(b))


def test_plans_that_could_hurt_or_cannot_fit_are_refused() -> None:
    check_plan(StepPlan(), force_per_amp_n=KF, force_limit_n=15.0)
    with pytest.raises(ConfigError, match=r"1\.6 A would press with about 15\.5 N"):
        check_plan(replace(PLAN, levels_a=(0.6, 1.0, 1.6)), force_per_amp_n=KF,
                   force_limit_n=15.0)
    with pytest.raises(ConfigError, match="must rise"):
        check_plan(replace(PLAN, levels_a=(0.6, 1.0, 0.8)), force_per_amp_n=KF,
                   force_limit_n=15.0)
    with pytest.raises(ConfigError, match="3 or more"):
        check_plan(replace(PLAN, levels_a=(0.6, 1.0)), force_per_amp_n=KF, force_limit_n=15.0)


def _qdd(*args: str) -> Ran:
    return qdd(*args)  # in-process (tests/clirun.py)


def test_qdd_calibrate_force_per_amp_on_the_sim_in_lockstep() -> None:
    # in simulated time, 1 s per step (the plan holds 3 s): 100 FT300 samples a step
    r = _qdd("calibrate", "force-per-amp", "--probe-blocked", "--hold", "1", "--lockstep",
             "--json")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert got["virtual_plant"] is True
    assert got["force_per_amp_n_per_a"] == pytest.approx(PlantParams().force_per_amp, rel=0.03)
    assert got["torque_constant_nm_per_a"] == pytest.approx(0.078, rel=0.03)
    assert len(got["steps"]) == 7
    assert all(50 <= s["samples"] <= 80 for s in got["steps"])  # 2/3 of 1 s at 100 Hz


def test_qdd_calibrate_force_per_amp_needs_the_confirmation_and_an_ft300() -> None:
    r = _qdd("calibrate", "force-per-amp")
    assert r.returncode == 2 and "--probe-blocked is required" in r.stderr
    r = _qdd("calibrate", "force-per-amp", "--probe-blocked", "--set", "sim.enabled=false")
    assert r.returncode == 2 and "ft300.enabled: this needs the FT300" in r.stderr
    r = _qdd("calibrate", "force-per-amp", "--probe-blocked", "--lockstep",
             "--set", "sim.enabled=false")
    assert r.returncode == 2 and "sim.enabled: --lockstep needs the virtual plant" in r.stderr


def test_another_commander_on_the_bus_refuses_the_steps(make: Callable[..., Bench]) -> None:
    b = make()
    with b.other_commander(), pytest.raises(MotorError,
                                            match="another process commands motor 104"):
        _steps(b)
    assert b.motor.counters.sent == 1 and b.motor.last_command_current_a == 0.0
