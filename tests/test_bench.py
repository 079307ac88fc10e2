"""The benchmark commands produce the documented output (no timing is asserted)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qdd_appliance.bench.loop import run_loop_bench
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile

from .clirun import qdd

ROOT = Path(__file__).resolve().parent.parent
FIELDS = ("scenario", "target_n", "controller", "mean_n", "rmse_n", "pct_over_150", "min_n",
          "max_n")


# a low target (with the plots) and the highest, one test each so the workers share them
@pytest.mark.parametrize("target", [5.0, 15.0])
def test_bench_force_json_static(tmp_path: Path, target: float) -> None:
    plot = ("--plot", str(tmp_path)) if target == 5.0 else ()
    r = qdd("bench", "force", "--json", "--trials", "1", "--scenario", "static",
            "--targets", f"{target:g}", *plot)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    cases = out["cases"]
    assert {c["controller"] for c in cases} == {"paper", "arm-pid", "model", "model-sensorless"}
    assert {c["role"] for c in cases} == {"paper", "arm-pid", "default", "sensorless"}
    assert {c["target_n"] for c in cases} == {target}
    for c in cases:
        assert all(k in c for k in FIELDS)
        assert c["scenario"] == "static"
        assert c["tissue"] == "porcine" and c["speed_m_s"] == 0.0
        if c["role"] in ("paper", "arm-pid"):
            assert c["exits"] == ["duration reached"]
        else:
            # the appliance's own estimator and cross-check were tuned on issue 3's plant;
            # on the re-founded one they may trip (docs/benchmarks.md): safely, and named
            assert all(e == "duration reached" or " N" in e for e in c["exits"])
        # every controller holds a static target on average (true contact force); the
        # sensorless one has no FT300 to take out the bias its friction model leaves
        tolerance = 1.0 if c["role"] == "sensorless" else 0.3
        assert abs(c["mean_n"] - c["target_n"]) < tolerance
        assert c["max_n"] < 20.0
        if c["role"] == "arm-pid" and c["target_n"] <= 10.0:
            # the arm holds the rigid tool still: what the FT300 shows is its own noise,
            # at the datasheet's level
            assert c["max_n"] - c["min_n"] < 0.5
            assert c["measured"]["std_n"] <= 0.1
    pngs = list(tmp_path.glob("*.png"))
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert bool(pngs) == bool(plot)


def test_bench_force_names_agree() -> None:
    from qdd_appliance.bench.force import SCENARIOS
    from qdd_appliance.cli.bench import SCENARIO_NAMES, TISSUE_CHOICES
    from qdd_appliance.plant.tissue import TISSUES

    assert SCENARIO_NAMES == SCENARIOS
    assert TISSUE_CHOICES == tuple(TISSUES) == ("porcine", "phantom")


def test_bench_loop_reports_every_figure() -> None:
    cfg = load_config("configs/sim.toml")
    result = run_loop_bench(cfg, load_profile(cfg.motor.profile), seconds=1.5)
    for key in ("achieved_rate_hz", "missed_deadlines", "jitter_ms_median", "jitter_ms_p99",
                "jitter_ms_max", "compute_ms_median", "compute_ms_p99", "can_frames_per_s",
                "bus_load_pct_at_1mbit"):
        assert key in result
    assert result["ticks"] > 0
    assert result["can_frames_per_s"] > 0  # one command and one reply per tick
