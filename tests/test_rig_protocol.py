"""``qdd rig protocol``: the paper's protocol through the recording path, on the virtual
plant in lockstep. Its numbers are ``qdd bench force``'s trial's for the same cases and
seeds (the bench's own run_trial and summary, without the recording); each trial's
recording opens with ``qdd plot``; bad options exit 2 naming what is wrong; a trip is
recorded as one and stops the protocol (or not, as asked)."""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from qdd_appliance import protocol
from qdd_appliance.app.recording import TRUE_FORCE, read_state
from qdd_appliance.bench import protocol as bench_protocol
from qdd_appliance.bench.force import summarise
from qdd_appliance.bench.protocol import ProtocolSpec, protocol_cases, run_protocol
from qdd_appliance.bench.trial import run_trial
from qdd_appliance.cli import rig as rig_cli
from qdd_appliance.cli.common import load
from qdd_appliance.plant.tissue import TISSUES
from qdd_appliance.protocol.frame import CanFrame
from qdd_appliance.protocol.profiles import load_profile

from .clirun import ROOT, qdd

# the paper's PID at 142.8 Hz: the cheapest appliance role in lockstep (about 0.5 s of CPU
# a breathing trial here); two targets, one trial each
ARGS = ("rig", "protocol", "--scenario", "breathing", "--targets", "2.5,5", "--trials", "1",
        "--role", "paper")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, dict[str, Any]]]:
    out = tmp_path_factory.mktemp("protocol") / "out"
    r = qdd(*ARGS, "--json", str(out))
    assert r.returncode == 0, r.stderr
    yield out, json.loads(r.stdout)


def _same(a: object, b: object) -> bool:
    """Equal, field by field, NaN equal to NaN (a metric that does not exist)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_numbers_are_bench_forces_for_the_same_seeds(run: tuple[Path, dict[str, Any]]
                                                     ) -> None:
    _, got = run
    cfg, prof = load(str(ROOT / "configs/sim.toml"), ())
    groups = protocol_cases(cfg, ProtocolSpec(("breathing",), (2.5, 5.0), 1, "paper"))
    # bench force's rows: its run_trial, no recording, and its summary of the trials
    want = [json.loads(json.dumps(summarise([run_trial(cfg, prof, c) for c in cases],
                                            "nominal").as_json())) for cases in groups]
    assert [c["target_n"] for c in want] == [2.5, 5.0]
    assert len(got["cases"]) == 2
    for mine, bench in zip(got["cases"], want, strict=True):
        assert _same(mine, bench), (mine, bench)
        assert math.isfinite(mine["measured"]["rmse_n"]) and mine["paper"] is not None
    trials = got["trials"]
    assert [(t["target_n"], t["seed"], t["tripped"]) for t in trials] == [
        (2.5, 1, False), (5.0, 1, False)]
    assert _same(trials[1]["true"]["rmse_n"], got["cases"][1]["rmse_n"])


def test_each_trial_is_a_recording_that_qdd_plot_opens(run: tuple[Path, dict[str, Any]],
                                                       tmp_path: Path) -> None:
    out, _ = run
    dirs = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert dirs == ["breathing-2.5N-trial1", "breathing-5N-trial1"]
    png = tmp_path / "plot.png"
    r = qdd("plot", str(out / dirs[1]), "-o", str(png))  # one plot: matplotlib is slow
    assert r.returncode == 0, r.stderr
    assert png.stat().st_size > 10_000
    for name in dirs:
        rec = out / name
        meta = json.loads((rec / "meta.json").read_text())
        assert (meta["controller"], meta["feedback"], meta["seed"]) == ("paper", "fused", 1)
        assert meta["force_n"] == float(name.split("-")[1][:-1])
        assert meta["exit_code"] == 0 and meta["rows_dropped"] == 0
        cols = read_state(rec)
        assert meta["rows"] == len(cols["t_s"]) > 1000
        ft = [f for f in cols["force_ft_n"] if math.isfinite(f)]
        true = cols[TRUE_FORCE]
        assert ft and max(true) > 0.8 * meta["force_n"]  # the plant's force, in contact
        assert (rec / "events.log").read_text().count("event #") >= 4


def test_each_recording_ends_at_zero_current(run: tuple[Path, dict[str, Any]]) -> None:
    out, _ = run
    prof = load_profile("ak60-6-servo")
    msgs = list(can.LogReader(str(out / "breathing-5N-trial1" / "can.asc")))
    sent = [m for m in msgs if not m.is_rx]
    assert len(sent) > 1000 and any(m.is_rx for m in msgs)
    last = protocol.decode_command(prof, CanFrame(sent[-1].arbitration_id,
                                                  bytes(sent[-1].data),
                                                  sent[-1].is_extended_id))
    assert isinstance(last, protocol.ServoCommand)
    assert last.packet is protocol.ServoPacket.CURRENT and last.value == 0.0


def test_summary_is_written_and_printed(run: tuple[Path, dict[str, Any]]) -> None:
    out, got = run
    lines = (out / "summary.csv").read_text().splitlines()
    assert lines[0].startswith("scenario,target_n,controller,role")
    assert [x.split(",")[1] for x in lines[1:]] == ["2.5000", "5.0000"]
    ft_rmse = lines[0].split(",").index("ft_rmse_n")
    assert float(lines[2].split(",")[ft_rmse]) == round(got["cases"][1]["measured"]["rmse_n"],
                                                        4)
    assert got["summary_file"] == str(out / "summary.csv")


def test_the_cli_names_agree_with_the_protocols() -> None:
    assert rig_cli.PROTOCOL_SCENARIOS == bench_protocol.SCENARIOS
    assert rig_cli.PROTOCOL_ROLES == bench_protocol.ROLES
    assert tuple(TISSUES) == rig_cli.PROTOCOL_TISSUES


def test_an_unknown_scenario_exits_2_naming_it(tmp_path: Path) -> None:
    r = qdd("rig", "protocol", "--scenario", "jog", str(tmp_path / "out"))
    assert r.returncode == 2
    assert "--scenario" in r.stderr and "'jog'" in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("targets", "says"), [
    ("5,19.5", "19.5 N is above the force limit less its margin (18.99 N)"),
    ("5,25", "'5,25': comma-separated forces in N, each in (0, 20]"),
])
def test_a_target_above_the_force_limit_exits_2_before_anything_runs(
        tmp_path: Path, targets: str, says: str) -> None:
    r = qdd("rig", "protocol", "--targets", targets, str(tmp_path / "out"))
    assert r.returncode == 2
    assert says in r.stderr and "--targets" in r.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_on_the_device_it_is_refused_before_anything_moves(tmp_path: Path) -> None:
    # a config without the virtual plant: against the running appliance (--remote), which
    # runs its own controller within its own force limit
    r = qdd("rig", "protocol", "--set", "sim.enabled=false", "--role", "paper",
            str(tmp_path / "out"))
    assert r.returncode == 2
    assert "platform.enabled: must be true" in r.stderr
    assert "--role paper: a running appliance runs its own controller" in r.stderr
    assert "15 N is above the force limit less its margin (14 N" in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("on_trip", "trials_run"), [("stop", 1), ("continue", 2)])
def test_a_trip_is_recorded_and_stops_the_protocol_unless_told(
        tmp_path: Path, on_trip: str, trials_run: int) -> None:
    out = tmp_path / "out"
    # a force-rate limit no contact can keep: every trial trips on touching the tissue
    r = qdd("rig", "protocol", "--scenario", "breathing", "--targets", "5", "--trials", "2",
            "--role", "paper", "--set", "safety.force_rate_limit_n_s=10",
            "--on-trip", on_trip, "--json", str(out))
    assert r.returncode == 1, r.stderr
    got = json.loads(r.stdout)
    assert got["tripped"] is True
    assert [t["tripped"] for t in got["trials"]] == [True] * trials_run
    assert ("tripped" in got["stopped"]) is (on_trip == "stop")
    meta = json.loads((out / "breathing-5N-trial1" / "meta.json").read_text())
    assert meta["tripped"] is True and meta["exit_code"] == 1
    assert "force" in meta["exit_reason"].lower()
    assert got["cases"][0]["trials"] == trials_run


def test_recordings_already_there_are_kept_unless_overwrite(
        run: tuple[Path, dict[str, Any]]) -> None:
    out, _ = run
    before = (out / "breathing-5N-trial1" / "state.csv").stat().st_mtime_ns
    r = qdd(*ARGS, str(out))
    assert r.returncode == 2
    assert "breathing-2.5N-trial1: already holds a recording (use --overwrite)" in r.stderr
    assert (out / "breathing-5N-trial1" / "state.csv").stat().st_mtime_ns == before


def test_a_stop_ends_the_protocol_at_zero_current(tmp_path: Path) -> None:
    cfg, prof = load(str(ROOT / "configs/sim.toml"), ())
    stop = threading.Event()
    stop.set()  # Ctrl-C before the first trial has armed
    result = run_protocol(cfg, prof, ProtocolSpec(("breathing",), (5.0,), 2, "paper"),
                          tmp_path, stop=stop)
    assert result.stopped == "stopped by operator" and len(result.trials) == 1
    assert result.trials[0].exit_reason == "stopped by operator"
    sent = [m for m in can.LogReader(str(tmp_path / "breathing-5N-trial1" / "can.asc"))
            if not m.is_rx]
    assert sent and bytes(sent[-1].data) == bytes(4)  # the zero-current command
