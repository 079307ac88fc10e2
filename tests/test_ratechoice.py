"""The boot's choice of rate for this host, and what a slower rate keeps."""

from __future__ import annotations

import itertools
import math
import threading
from dataclasses import replace

import pytest

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.appliance.core import Appliance
from qdd_appliance.appliance.ratechoice import PathTiming, bare_loop_ns, choose_rate, rates
from qdd_appliance.config.app import AppConfig, load_config
from qdd_appliance.link import telemetry
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol.profiles import FirmwareProfile, load_profile
from qdd_appliance.safety.interlocks import Interlocks
from qdd_appliance.safety.states import State

CFG = load_config("configs/sim.toml")


def _timing(p99_us: float) -> PathTiming:
    return PathTiming(p50_s=p99_us * 0.6e-6, p99_s=p99_us * 1e-6, ticks=500, bare_loop_ns=100.0)


@pytest.mark.parametrize(("p99_us", "rate"), [(120.0, 1000.0), (700.0, 500.0),
                                              (1500.0, 250.0), (2500.0, None)])
def test_the_highest_rate_whose_half_period_holds_the_p99(p99_us: float,
                                                          rate: float | None) -> None:
    choice = choose_rate(CFG, lambda _period: _timing(p99_us))
    assert choice.rate_hz == rate
    assert f"{p99_us:.0f} us" in choice.reason  # it says why
    if rate is None:
        assert "no configured rate fits" in choice.reason


def test_lockstep_takes_the_highest_rate_untimed() -> None:
    choice = choose_rate(CFG, None)
    assert choice.rate_hz == 1000.0 and "lockstep" in choice.reason


def test_a_fallback_the_sensorless_dither_cannot_use_is_skipped() -> None:
    cfg = replace(CFG, control=replace(CFG.control, feedback="sensorless"))
    usable = dict(rates(cfg))
    assert usable[500.0] is None and "dither" in (usable[250.0] or "")
    assert choose_rate(cfg, lambda _p: _timing(1500.0)).rate_hz is None  # 250 Hz would fit


def test_each_rate_is_timed_at_its_own_period() -> None:
    asked: list[float] = []

    def measure(period_s: float) -> PathTiming:
        asked.append(period_s)
        return _timing(1500.0 if period_s < 0.002 else 600.0)  # colder, slower ticks

    assert choose_rate(CFG, measure).rate_hz == 500.0
    assert asked == [0.001, 0.002]


def test_the_speed_reference_is_a_plausible_loop() -> None:
    ns = bare_loop_ns(20_000)
    assert 1.0 < ns < 10_000.0


def test_a_slower_rate_keeps_the_status_timeout_and_the_lost_time_per_burst() -> None:
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=True)
    before = (locks.status_timeout_s, locks.deadline_burst)
    locks.set_rate(250.0)
    assert locks.status_timeout_s == before[0]  # the same seconds without a status
    assert locks.deadline_burst == before[1] // 4  # the same 50 ms of lost deadlines


def test_a_fault_reset_counts_only_misses_after_it() -> None:
    """The scheduler's miss count is cumulative: after a reset, 10916 old misses are not
    a new burst (the red team's finding); new ones still are."""
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=False)
    locks.reset(100.0, missed=10916)
    assert locks._deadlines(100.5, 10916) is None
    trip = locks._deadlines(100.6, 10916 + CFG.safety.deadline_burst + 1)
    assert trip is not None and "deadlines missed" in trip.cause


def _appliance(timer_p99_us: float) -> tuple[AppConfig, Appliance, VirtualPlant]:
    cfg = CFG
    rig = configured_rig(cfg, load_profile(cfg.motor.profile), prefix="rate")

    def slow_host(_cfg: AppConfig, _prof: FirmwareProfile, _model: object,
                  _period_s: float) -> PathTiming:
        return _timing(timer_p99_us)

    return cfg, rig.appliance(cfg, path_timer=slow_host), rig.plant


def test_a_slow_host_runs_at_500_hz_within_the_limits() -> None:
    """The rate the boot chose is the loop's, and safety holds at it. (Whether the default
    gains hold force as well at 500 Hz as at 1 kHz is the controller's business: on the
    physical plant they do not yet, and the stopping bound trips before the limit.)"""
    cfg, app, plant = _appliance(700.0)
    plant_force: list[float] = []
    ticks: list[float] = []

    def on_tick(t: float) -> None:
        ticks.append(t)
        plant_force.append(plant.state.contact_n)  # the true contact force

    app.run(threading.Event(), duration_s=6.0, on_tick=on_tick)
    boot = app.machine.events[0]
    assert "rate 500 Hz" in boot.cause and "700 us" in boot.cause
    assert app.snapshot is not None and app.snapshot.rate_target_hz == 500.0
    periods = {round(b - a, 6) for a, b in itertools.pairwise(ticks[100:])}
    assert periods == {0.002}
    assert any(e.to_state is State.IN_CONTACT for e in app.machine.events)
    assert max(plant_force) < cfg.safety.force_limit_n
    assert app.motor.last_command_current_a == 0.0


def test_a_host_too_slow_for_every_rate_refuses_to_arm() -> None:
    _cfg, app, _plant = _appliance(2500.0)
    reason = app.run(threading.Event(), duration_s=2.0)
    assert app.state is State.FAULT
    assert "no configured rate fits this host" in reason
    assert not any(e.to_state is State.ARMED for e in app.machine.events)
    assert app.motor.last_command_current_a == 0.0


def test_loop_stats_carry_the_recent_compute_percentiles() -> None:
    ring = [math.nan] * 10 + [100e-6] * 98 + [300e-6, 900e-6]
    msg = telemetry.loop_stats(1.0, None, telemetry_drops=0, compute_s=ring)
    assert msg.compute_median == pytest.approx(100.0)
    assert msg.compute_p99 == pytest.approx(300.0)
    empty = telemetry.loop_stats(1.0, None, telemetry_drops=0)
    assert math.isnan(empty.compute_median)


def test_set_zero_is_refused_away_from_the_home_end() -> None:
    """The red team's finding: set-zero in STANDBY with the probe at 23.7 mm moved the
    origin, and the next arm tripped on travel. Now it is refused, and nothing is sent."""
    from qdd_appliance.plant.params import PlantParams
    from qdd_appliance.safety.machine import Verdict

    cfg = replace(CFG, control=replace(CFG.control, auto_arm=False))
    rig = configured_rig(cfg, load_profile(cfg.motor.profile),
                         params=PlantParams(start_position_m=0.0237), prefix="zero")
    app = rig.appliance(cfg)
    motor = app.motor
    verdicts: list[Verdict] = []
    sent: list[object] = []
    stop = threading.Event()

    def on_tick(t: float) -> None:
        if t > 0.2 and not verdicts:
            app.submit("set_zero", reply=verdicts.append)
        sent.append(motor.last_command)
        if verdicts and t > 0.3:
            stop.set()

    app.run(stop, duration_s=2.0, on_tick=on_tick)
    assert verdicts and not verdicts[0].accepted
    assert "home end" in verdicts[0].reason and "23.7 mm" in verdicts[0].reason
    assert all(f is None or f.arbitration_id >> 8 != 5 for f in sent)  # no SET_ORIGIN
