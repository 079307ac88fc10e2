"""``qdd bench link`` runs end to end (structure only: its numbers are wall-clock)."""

from __future__ import annotations

from qdd_appliance.bench.link import command_round_trip, fleet_latency, table, telemetry_latency
from qdd_appliance.config.app import AppConfig, load_config
from qdd_appliance.protocol.profiles import load_profile

from .realtime import RELAXED

#: The round trips run the appliance in real time: on a busy machine, with the timing
#: interlocks at their defaults, a set-force was answered FAILED; relaxed to their
#: bounds as every real-time test here (tests/realtime.py), none was.
RELAXED_OVERRIDES = [v for v in RELAXED if v != "--set"]


def _config() -> AppConfig:
    return load_config("configs/sim.toml", env={}, overrides=RELAXED_OVERRIDES)


def test_bench_link_measures_telemetry_and_round_trips() -> None:
    tel = telemetry_latency(200.0, 0.3)
    assert tel["sent"] == 60 and tel["received"] + tel["dropped"] == 60
    assert tel["received"] > 0 and tel["latency_ms"]["median"] > 0
    cfg = _config()
    cmd = command_round_trip(cfg, load_profile(cfg.motor.profile), 3)
    assert cmd["results"] == {"ACCEPTED": 3} and cmd["rtt_ms"]["median"] > 0
    assert "LinkService" in cmd["target"]
    text = table({"telemetry": [tel], "command": cmd})
    assert "command round trips" in text and "results: ACCEPTED 3" in text
    assert "{" not in text  # a table for people, not a Python dict
    assert text.splitlines()[2].split()[0] == "200"  # the telemetry row at 200 Hz


def test_bench_link_round_trips_under_a_flood() -> None:
    cfg = _config()
    cmd = command_round_trip(cfg, load_profile(cfg.motor.profile), 3, flood=True)
    assert cmd["results"] == {"ACCEPTED": 3} and cmd["oversized_dropped"] >= 1
    assert "flooded" in cmd["target"]
    text = table({"telemetry": [], "command_flooded": cmd})
    assert "oversized dropped" in text and "flooded" in text


def test_bench_link_measures_a_fleet_behind_one_router() -> None:
    fleet = fleet_latency(100.0, 0.3, appliances=3)
    assert fleet["appliances"] == 3 and fleet["sent"] == 90
    assert fleet["received"] + fleet["dropped"] == 90 and fleet["received"] > 0
    text = table({"telemetry": [], "fleet": fleet})
    assert "fleet: 3 appliances behind one router, 100 Hz each" in text
