"""The friction sweep (qdd_appliance.calibration.friction): its fit against the plant's friction,
and its guards, in lockstep on the virtual plant through the real driver; then
``qdd calibrate friction --lockstep`` on the in-process plant, and a signal ending it in real
time."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from qdd_appliance.calibration.friction import SweepPlan, check_plan, fit_friction, run_sweep
from qdd_appliance.errors import (
    CalibrationError,
    ConfigError,
    MotorError,
    MotorFault,
    StatusTimeout,
)
from qdd_appliance.plant.params import PlantParams

from .clirun import qdd
from .plantbench import Bench, bench_factory

ROOT = Path(__file__).resolve().parents[1]
R = PlantParams().pulley_radius_m
KF = 6 * 0.078 / R  # N K_t / r, the profile's nominal force per amp
PLAN = SweepPlan()
FREE = {"surface_m": 10.0, "probe_angle_deg": 90.0}


@pytest.fixture
def make() -> Iterator[Callable[..., Bench]]:
    with bench_factory(seed=1, collect_forces=False) as bench:
        yield lambda **params: bench(**{**FREE, **params})


def _watch(out: list[float], value: Callable[[], float]) -> Callable[[], bool]:
    """A ``stop`` that never stops: it records ``value()`` every tick."""
    def stop() -> bool:
        out.append(value())
        return False
    return stop


def _coulomb(p: PlantParams) -> float:
    return p.gearbox_coulomb_n + p.rail_coulomb_n


def test_the_fit_finds_the_plants_friction_and_damping(make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.015)
    segments = run_sweep(b.motor, b.clock, PLAN, radius_m=R)
    fit = fit_friction(segments, PLAN, force_per_amp_n=KF)
    p = b.plant.params
    assert fit.segments_used == fit.segments_run == 8
    assert fit.coulomb_n == pytest.approx(_coulomb(p), rel=0.03)
    nominal = p.motor_damping_nm_s_per_rad * (p.gear_ratio / R) ** 2 + p.rail_viscous_n_s_per_m
    assert fit.damping_n_s_per_m == pytest.approx(nominal, rel=0.03)
    assert abs(fit.bias_n) < 0.1  # horizontal: nothing pulls along the rail
    assert sorted(v > 0 for v in fit.speeds_m_s) == [False] * 4 + [True] * 4
    b.assert_ends_at_zero()


def test_gravity_along_the_rail_is_the_bias_not_friction(make: Callable[..., Bench]) -> None:
    b = make(probe_angle_deg=0.0, start_position_m=0.002)  # pointing down, as on the arm
    fit = fit_friction(run_sweep(b.motor, b.clock, PLAN, radius_m=R), PLAN,
                       force_per_amp_n=KF)
    p = b.plant.params
    assert fit.bias_n == pytest.approx(-p.gravity_n, rel=0.05)  # gravity helps it out
    assert fit.coulomb_n == pytest.approx(_coulomb(p), rel=0.03)
    # 0.5 A cannot lift the probe against friction: that segment is left out
    assert fit.segments_used < fit.segments_run


@pytest.mark.parametrize("start_m", [0.0, 0.047])
def test_segments_end_at_the_travel_guards(make: Callable[..., Bench], start_m: float) -> None:
    plan = replace(PLAN, levels_a=(1.1, 1.1), segment_s=4.0)  # it would cross the rail
    b = make(start_position_m=start_m)
    positions: list[float] = []
    segments = run_sweep(b.motor, b.clock, plan, radius_m=R,
                         stop=_watch(positions, lambda: b.plant.state.x))
    assert len(segments) == 4 and all(s.cut_short for s in segments)
    # the first goes towards the room: outward from the retracted end, inward from the outer
    assert (segments[0].amps > 0) == (start_m < 0.02)
    assert plan.travel_min_m - 0.0005 <= min(positions[200:])
    assert max(positions) <= plan.travel_max_m  # never past the soft limit
    b.assert_ends_at_zero()


def test_a_runaway_speed_stops_it_at_zero(make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.015)
    with pytest.raises(CalibrationError, match=r"mm/s.*above the sweep's 5 mm/s"):
        run_sweep(b.motor, b.clock, replace(PLAN, speed_limit_m_s=0.005), radius_m=R)
    b.assert_ends_at_zero()


def test_a_silent_motor_is_a_status_timeout_before_anything_moves(
        make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.015)
    b.faults.silent = True
    with pytest.raises(StatusTimeout, match="no status from motor"):
        run_sweep(b.motor, b.clock, PLAN, radius_m=R)
    assert b.motor.last_command_current_a == 0.0


def _after(ticks: int, action: Callable[[], object]) -> Callable[[], bool]:
    n = [0]

    def stop() -> bool:
        n[0] += 1
        if n[0] == ticks:
            action()
        return False

    return stop


def test_a_motor_that_goes_quiet_mid_sweep_stops_it(make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.015)

    def mute() -> None:
        b.faults.silent = True

    with pytest.raises(StatusTimeout):
        run_sweep(b.motor, b.clock, PLAN, radius_m=R, stop=_after(500, mute))
    b.faults.silent = False
    b.assert_ends_at_zero()


def test_a_motor_error_mid_sweep_stops_it(make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.015)

    def overheat() -> None:
        b.faults.error_code = 1

    with pytest.raises(MotorFault):
        run_sweep(b.motor, b.clock, PLAN, radius_m=R, stop=_after(1200, overheat))
    b.faults.clear()
    b.assert_ends_at_zero()


def test_a_signal_stops_it_at_zero(make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.015)
    n = [0]

    def stop() -> bool:
        n[0] += 1
        return n[0] > 900

    with pytest.raises(CalibrationError, match="stopped by a signal"):
        run_sweep(b.motor, b.clock, PLAN, radius_m=R, stop=stop)
    b.assert_ends_at_zero()


def test_a_blocked_probe_is_refused_and_never_pressed_past_the_stall_force(
        make: Callable[..., Bench]) -> None:
    # a hand on the probe: a stiff surface 1 mm out
    b = make(start_position_m=0.010, surface_m=0.011, tissue_exponent=1.0,
             tissue_stiffness=2.0e4, probe_angle_deg=90.0)
    pressed: list[float] = []
    with pytest.raises(CalibrationError, match="slid steadily in"):
        fit_friction(run_sweep(b.motor, b.clock, PLAN, radius_m=R,
                               stop=_watch(pressed, lambda: b.plant.state.contact_n)),
                     PLAN, force_per_amp_n=KF)
    assert max(pressed) > 3.0  # it did press
    assert max(pressed) <= KF * max(PLAN.levels_a) < 15.0  # never past the stall force
    b.assert_ends_at_zero()


def test_a_surface_met_mid_sweep_is_left_out_of_the_fit(make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.010, surface_m=0.015, tissue_exponent=1.0,
             tissue_stiffness=2.0e4)
    fit = fit_friction(run_sweep(b.motor, b.clock, PLAN, radius_m=R), PLAN,
                       force_per_amp_n=KF)
    assert fit.segments_used < fit.segments_run  # the segments that slowed on it
    assert fit.coulomb_n == pytest.approx(_coulomb(b.plant.params), rel=0.03)


def test_plans_that_could_hurt_or_cannot_run_are_refused() -> None:
    check_plan(PLAN, force_per_amp_n=KF, force_limit_n=15.0)  # the default plan is fine
    with pytest.raises(ConfigError, match=r"2 A would press a blocked probe with 19\.4 N"):
        check_plan(replace(PLAN, levels_a=(1.0, 2.0)), force_per_amp_n=KF, force_limit_n=15.0)
    with pytest.raises(ConfigError, match="positive currents"):
        check_plan(replace(PLAN, levels_a=(0.5, -0.5)), force_per_amp_n=KF, force_limit_n=15.0)
    with pytest.raises(ConfigError, match="no room inside"):
        check_plan(replace(PLAN, travel_max_m=0.006), force_per_amp_n=KF, force_limit_n=15.0)


def _qdd(*args: str) -> subprocess.Popen[str]:
    """In its own process: for the signal test."""
    return subprocess.Popen([sys.executable, "-m", "qdd_appliance", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def test_qdd_calibrate_friction_on_the_sim_in_lockstep() -> None:
    # in-process, in simulated time; the sweep in real time (the sim's plant on its thread,
    # the host's clock) is the SIGTERM test's below, and the device path's real-time
    # sweep is tests/test_calibration_device.py's
    r = qdd("calibrate", "friction", "--probe-free", "--lockstep", "--json")
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    p = PlantParams()  # configs/sim.toml's plant: the defaults, probe pointing down
    assert got["virtual_plant"] is True
    assert got["gear_coulomb_n"] == pytest.approx(p.gearbox_coulomb_n, rel=0.06)
    assert got["friction_bias_n"] == pytest.approx(-p.gravity_n, rel=0.06)
    assert got["friction_damping_n_s_per_m"] == pytest.approx(
        got["friction_damping_nominal_n_s_per_m"], rel=0.06)
    # the same damping in the model's own units, ready for [model]
    assert got["motor_damping_nm_s_per_rad"] == pytest.approx(
        p.motor_damping_nm_s_per_rad, rel=0.06)


def test_qdd_calibrate_friction_needs_the_probe_free_confirmation_and_lockstep_the_sim() -> None:
    r = qdd("calibrate", "friction")
    assert r.returncode == 2 and "--probe-free is required" in r.stderr
    r = qdd("calibrate", "friction", "--probe-free", "--lockstep", "--set", "sim.enabled=false")
    assert r.returncode == 2 and "sim.enabled: --lockstep needs the virtual plant" in r.stderr


def test_sigterm_ends_qdd_calibrate_friction_as_a_stop() -> None:
    proc = _qdd("calibrate", "friction", "--probe-free")
    assert proc.stderr is not None
    assert "Ctrl-C stops it at zero current" in proc.stderr.readline()  # handlers are in
    assert "friction sweep: segment 1/" in proc.stderr.readline()  # the sweep under way
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "stopped by a signal; zero current sent" in err


def test_another_commander_on_the_bus_refuses_the_sweep(make: Callable[..., Bench]) -> None:
    b = make(start_position_m=0.015)
    with b.other_commander(), pytest.raises(MotorError,
                                            match="another process commands motor 104"):
        run_sweep(b.motor, b.clock, PLAN, radius_m=R)
    assert b.motor.counters.sent == 1 and b.motor.last_command_current_a == 0.0


@pytest.mark.parametrize("profile", ["ak60-6-servo", "ak80-9-servo", "ak80-9-mit-v1"])
def test_the_plans_press_the_same_forces_on_every_motor(profile: str) -> None:
    """The levels are sized in force at the probe: an AK80-9 (2.2 times the force per amp)
    gets smaller currents, not a refusal, and never more force than the AK60-6's."""
    from qdd_appliance.calibration.characterize import force_per_amp_nominal, step_plan, sweep_plan
    from qdd_appliance.calibration.forceperamp import check_plan as check_steps
    from qdd_appliance.config.app import load_config
    from qdd_appliance.protocol.profiles import load_profile

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs/sim.toml",
                      overrides=[f"motor.profile={profile}"])
    prof = load_profile(profile)
    kf = force_per_amp_nominal(cfg, prof)
    sweep, steps = sweep_plan(cfg, prof), step_plan(cfg, prof)
    check_plan(sweep, force_per_amp_n=kf, force_limit_n=cfg.safety.force_limit_n)
    check_steps(steps, force_per_amp_n=kf, force_limit_n=cfg.safety.force_limit_n)
    assert kf * max(sweep.levels_a) == pytest.approx(KF * max(PLAN.levels_a))
    assert kf * max(steps.levels_a) == pytest.approx(KF * 1.2)
    assert max(steps.levels_a) <= prof.current_limit_a
