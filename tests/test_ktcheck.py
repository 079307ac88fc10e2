"""The running force-per-amp check (estimation/ktcheck.py) and what the appliance does
with it (appliance/ktwatch.py): the fit, the bands, the config keys, a lockstep run."""

from __future__ import annotations

import itertools
import math
import threading
from dataclasses import replace

import numpy as np
import pytest

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.appliance.ktwatch import HOLD_S, SCALE_RATE_PER_S, KtBands, KtWatch
from qdd_appliance.config.app import AppConfig, load_config, parse_config
from qdd_appliance.errors import ConfigError
from qdd_appliance.estimation.ktcheck import KtCheck
from qdd_appliance.estimation.model import NominalModel
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.faults import Fault

MODEL = NominalModel(force_per_amp=9.7, reflected_mass_kg=0.38, damping_n_s_per_m=464.0,
                     gear_coulomb_n=3.0, rail_coulomb_n=0.3, friction_velocity_m_s=0.002,
                     probe_mass_kg=0.3, probe_angle_deg=0.0, pulley_radius_m=0.04825)


def _feed(check: KtCheck, kf_true: float, seconds: float, seed: int = 1,
          friction_n: float = 3.5, weight_error_n: float = 0.4) -> None:
    """The motor's force balance of a plant whose force per amp is ``kf_true`` (and whose
    friction and probe weight differ from the model's), at 1 kHz, an FT300 sample of it
    every 10 ms, 10 ms late, with the FT300's noise."""
    rng = np.random.default_rng(seed)
    m = MODEL
    belt: list[tuple[float, float]] = []
    for k in range(int(seconds * 1000)):
        t = k * 0.001
        v = 0.02 * math.sin(2 * math.pi * 0.25 * t) + 0.01 * math.sin(2 * math.pi * 3.0 * t)
        a = (0.02 * 2 * math.pi * 0.25 * math.cos(2 * math.pi * 0.25 * t)
             + 0.01 * 2 * math.pi * 3.0 * math.cos(2 * math.pi * 3.0 * t))
        i = 0.8 + 0.6 * math.sin(2 * math.pi * 0.7 * t) + 0.3 * rng.standard_normal()
        fb = (kf_true * i - m.reflected_mass_kg * a - m.damping_n_s_per_m * v
              - friction_n * math.tanh(v / m.friction_velocity_m_s))
        check.see(t, i, v)
        # the FT300 reads the belt side plus the weight (the true one) less rail friction
        belt.append((t, fb + m.gravity_n + weight_error_n - m.rail_friction(v)))
        if k % 10 == 0 and k >= 10:
            tm, f = belt[-11]
            check.update(f + 0.56 * rng.standard_normal(), tm)


def test_the_fit_finds_a_motor_ten_percent_stronger_within_two_percent() -> None:
    check = KtCheck(MODEL)
    assert math.isnan(check.ratio)  # nothing fitted yet: not confident
    _feed(check, 1.10 * MODEL.force_per_amp, 3.0)
    assert check.ratio == pytest.approx(1.10, abs=0.02)
    assert check.rejected == 0


def test_the_fit_on_the_nominal_motor_stays_in_the_warn_band() -> None:
    check = KtCheck(MODEL)
    _feed(check, MODEL.force_per_amp, 3.0, seed=2)
    assert abs(check.ratio - 1.0) < 0.02


def test_non_finite_samples_are_ignored_and_a_diverging_fit_restarts() -> None:
    check = KtCheck(MODEL)
    check.see(0.0, 1.0, 0.02)
    check.see(0.001, 1.0, 0.02)
    assert not check.update(math.nan, 0.001)
    check._fit((1.0, 0.0, 0.0), math.inf)
    assert check.rejected == 1
    assert check.theta[0] == MODEL.force_per_amp  # back to the prior


class _Fixed(KtCheck):
    def __init__(self) -> None:
        super().__init__(MODEL)
        self.value = math.nan

    @property
    def ratio(self) -> float:
        return self.value


def _watch() -> tuple[KtWatch, _Fixed]:
    check = _Fixed()
    return KtWatch(check, KtBands(warn=0.05, derate=0.08, derate_max=0.20, trip=0.30)), check


def test_a_drift_warns_then_derates_bumplessly_then_trips_named() -> None:
    watch, check = _watch()
    check.value = 1.06
    assert watch.judge(1.0) == (None, None)  # outside the warn band, not yet for HOLD_S
    note, trip = watch.judge(1.0 + HOLD_S)
    assert trip is None and note is not None and "past 5 %" in note
    assert watch.scale == 1.0
    check.value = 1.12
    note, trip = watch.judge(1.6)
    assert trip is None and note is not None and "derating" in note  # at once
    scales = []
    for k in range(1, 200):
        watch.judge(1.6 + 0.01 * k)
        scales.append(watch.scale)
    assert all(b - a <= SCALE_RATE_PER_S * 0.01 + 1e-12 for a, b in itertools.pairwise(scales))
    assert watch.scale == pytest.approx(1.12)
    check.value = 1.5  # past the trip band: for HOLD_S, then the trip
    assert watch.judge(4.0)[1] is None
    note, trip = watch.judge(4.0 + HOLD_S)
    assert trip is not None and trip.fault is Fault.FT_DISAGREE
    assert "force per amp" in trip.cause and "wrong motor" in trip.cause
    assert watch.scale <= 1.20  # never past derate_max


def test_a_weaker_motor_is_warned_of_but_never_derated_nor_a_nan_acted_on() -> None:
    watch, check = _watch()
    check.value = math.nan
    assert watch.judge(1.0) == (None, None)
    check.value = 0.85
    notes = [watch.judge(1.1 + 0.01 * k) for k in range(100)]
    assert sum(n is not None for n, _ in notes) == 1  # one warning
    assert all(t is None for _, t in notes)
    assert watch.scale == 1.0  # more current for the same belief: never


def test_the_scale_never_exceeds_the_derate_ceiling_nor_comes_back_down() -> None:
    watch, check = _watch()
    check.value = 1.25  # inside the trip band, past the ceiling
    for k in range(300):
        watch.judge(0.01 * k)
    assert watch.scale == pytest.approx(1.20)
    check.value = 1.0
    watch.judge(3.1)
    assert watch.scale == pytest.approx(1.20)


@pytest.mark.parametrize(("key", "value"), [("kt_derate_pct", 3.0), ("kt_trip_pct", 8.0),
                                            ("kt_derate_max_pct", 30.0),
                                            ("kt_warn_pct", -1.0)])
def test_bad_band_keys_are_named(key: str, value: float) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_config({"model": {key: value}}, source="test.toml")
    assert f"model.{key}" in str(exc.value)


def _rig_cfg(kt_factor: float, feedback: str = "fused") -> AppConfig:
    cfg = load_config("configs/sim.toml")
    return replace(cfg, model=replace(cfg.model, kt_check=True),
                   control=replace(cfg.control, feedback=feedback),  # type: ignore[arg-type]
                   sim=replace(cfg.sim, motion_start_s=2.0, params=cfg.sim.params.scaled(
                       torque_constant_nm_per_a=kt_factor)))


def test_sensorless_has_no_check() -> None:
    cfg = _rig_cfg(1.10, feedback="sensorless")
    rig = configured_rig(cfg, load_profile(cfg.motor.profile), prefix="ktsl")
    try:
        assert rig.appliance(cfg).kt_watch is None
    finally:
        rig.close()


def test_a_motor_ten_percent_stronger_is_derated_and_does_not_press_harder() -> None:
    cfg = _rig_cfg(1.10)
    rig = configured_rig(cfg, load_profile(cfg.motor.profile), prefix="ktrun")
    try:
        app, plant = rig.appliance(cfg), rig.plant
        forces: list[float] = []
        reason = app.run(threading.Event(), duration_s=3.5,
                         on_tick=lambda t: forces.append(plant.state.contact_n))
    finally:
        rig.close()
    assert reason == "duration reached"
    assert app.kt_watch is not None
    causes = [ev.cause for ev in app.machine.events]
    assert any("derating" in c for c in causes), causes
    assert 1.05 <= app.kt_watch.scale <= 1.20  # derated, within the ceiling
    assert max(forces) < cfg.control.force_n + 1.5
