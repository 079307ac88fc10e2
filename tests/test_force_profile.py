"""Force profiles (issue 17): the segments' setpoints, the exact bounds a profile is
checked with, the files, the breathing phase, and the appliance playing one."""

from __future__ import annotations

import math
import random
from itertools import pairwise
from pathlib import Path

import pytest

from qdd_appliance.bench.profilebench import run_profile
from qdd_appliance.cli.common import load
from qdd_appliance.config.profilefile import load_profile_file, parse_profile, profile_problems
from qdd_appliance.control.forceprofile import (
    Breathing,
    ForceProfile,
    Hold,
    Ramp,
    Sine,
    Step,
)
from qdd_appliance.errors import ConfigError
from qdd_appliance.estimation.breathing import BreathingPhase

from .clirun import qdd

CFG, FIRMWARE = load("configs/sim.toml", ())
ALL = ForceProfile(4.0, (Hold(1.0), Ramp(8.0, 2.0), Step(5.0, 5.0), Sine(1.5, 0.5, 4.0),
                         Breathing(7.0, 180.0, 90.0, 8.0)))


def test_each_segment_gives_its_setpoint() -> None:
    p = ALL
    assert p.at(0.5) == 4.0
    assert p.at(2.0) == pytest.approx(6.0)  # half way up the ramp
    assert p.at(3.0) == pytest.approx(8.0)
    assert p.at(3.2) == pytest.approx(7.0)  # the step down at 5 N/s
    assert p.at(3.6) == pytest.approx(5.0)
    assert p.at(3.6 + 0.5) == pytest.approx(6.5)  # the sine's peak after a quarter period
    t_b = 3.6 + 4.0
    assert p.at(t_b + 1.0, phase=math.pi) == 7.0  # in the window
    assert p.at(t_b + 1.0, phase=0.0) == pytest.approx(5.0)  # out of it
    assert p.at(t_b + 1.0) == pytest.approx(5.0)  # phase unknown: holds
    assert p.at(1e6) == p.end_n == pytest.approx(5.0)


def test_the_bounds_are_exact() -> None:
    """Peak, floor and the steepest slope, against the profile sampled at 1 kHz (the
    breathing window at every phase)."""
    p = ALL
    sampled = p.samples()
    assert p.peak_n() >= max(sampled) - 1e-9 and p.peak_n() == pytest.approx(8.0)
    assert p.floor_n() <= min(sampled) + 1e-9 and p.floor_n() == pytest.approx(3.5)
    slope = max(abs(b - a) / 0.001 for a, b in pairwise(sampled))
    assert slope <= p.max_rate_n_s() + 1e-6
    assert p.max_rate_n_s() == pytest.approx(max(2.0, 5.0, 2 * math.pi * 0.5 * 1.5,
                                                 Breathing(7.0, 180.0, 90.0, 8.0)
                                                 .edge_rate_n_s(5.0)))


def test_an_unsafe_profile_is_refused_with_every_reason() -> None:
    p = load_profile_file("configs/profiles/unsafe.toml")
    problems = profile_problems(p, CFG)
    assert any("above 14 N" in x for x in problems)
    assert any("faster than the controller's working setpoint" in x for x in problems)
    low = ForceProfile(2.0, (Ramp(0.3, 1.0),))
    assert any("contact threshold" in x for x in profile_problems(low, CFG))
    with pytest.raises(ValueError, match="above 14 N"):
        run_profile(CFG, FIRMWARE, p)


@pytest.mark.parametrize(("data", "key"), [
    ({"start_n": 5.0}, "segment"),
    ({"start_n": -1.0, "segment": [{"hold_s": 1.0}]}, "start_n"),
    ({"start_n": 5.0, "segment": [{"hold_s": 1.0, "rate_n_s": 2.0}]}, "segment[0].rate_n_s"),
    ({"start_n": 5.0, "segment": [{"ramp_to_n": 6.0}]}, "segment[0].duration_s"),
    ({"start_n": 5.0, "segment": [{"hold_s": 1.0, "ramp_to_n": 6.0}]}, "segment[0]"),
    ({"start_n": 5.0, "segment": [{"sine_amplitude_n": "big", "sine_hz": 1.0,
                                   "duration_s": 1.0}]}, "segment[0].sine_amplitude_n"),
    ({"start_n": 5.0, "speed": 1, "segment": [{"hold_s": 1.0}]}, "speed"),
])
def test_a_bad_profile_names_its_key(data: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_profile(data)  # type: ignore[arg-type]
    assert err.value.key == key


def test_a_csv_profile_interpolates_its_points(tmp_path: Path) -> None:
    f = tmp_path / "p.csv"
    f.write_text("t_s,force_n\n0,4\n2,6\n3,6\n")
    p = load_profile_file(f)
    assert p.at(1.0) == pytest.approx(5.0) and p.at(2.5) == pytest.approx(6.0)
    f.write_text("t_s,force_n\n0,4\n2,6\n1,6\n")
    with pytest.raises(ConfigError, match="increasing"):
        load_profile_file(f)


def test_the_breathing_phase_follows_a_noisy_cycle() -> None:
    """The paper's breathing (14.6 cycles/min, 9.9 mm) as surface velocity with 5 mm/s
    of noise: the period within 3 %, the phase within 25 degrees after three cycles."""
    rng = random.Random(3)
    w = 2 * math.pi * 14.6 / 60
    tracker = BreathingPhase()
    errors = []
    for k in range(int(25.0 / 0.001)):
        t = k * 0.001
        # the surface x = -A cos(w t): nearest home (phase 0) at t = 0
        v = 0.0099 * w * math.sin(w * t) + rng.gauss(0.0, 0.005)
        ph = tracker.update(t, v)
        if t > 15.0:
            errors.append(abs(math.remainder(ph - (w * t) % (2 * math.pi), 2 * math.pi)))
    assert tracker.period_s == pytest.approx(60 / 14.6, rel=0.03)
    assert max(errors) < math.radians(25)


def test_the_appliance_tracks_a_ramp_and_a_sine() -> None:
    ramp = run_profile(CFG, FIRMWARE, load_profile_file("configs/profiles/ramp.toml"))
    assert ramp.exit == "done" and ramp.max_n == pytest.approx(8.0, abs=0.5)
    assert ramp.rmse_n < 0.4
    sine = run_profile(CFG, FIRMWARE, load_profile_file("configs/profiles/sine.toml"))
    assert sine.exit == "done" and sine.rmse_n < 0.4
    assert sine.min_n < 4.0 < 6.0 < sine.max_n  # it really swung


def test_bench_force_profile_cli() -> None:
    bad = qdd("bench", "force", "--profile", "configs/profiles/unsafe.toml")
    assert bad.returncode == 2 and "above 14 N" in bad.stderr
