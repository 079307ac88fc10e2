"""`qdd record` and `qdd plot`: CAN log + full-rate state CSV, and PNG plots of them."""

from __future__ import annotations

import csv
import itertools
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import can
import pytest

from qdd_appliance import protocol
from qdd_appliance.app.recording import (
    COLUMNS,
    RecordingError,
    StateRecorder,
    read_state,
)
from qdd_appliance.protocol import CanFrame, MotorStatus
from qdd_appliance.protocol.profiles import load_profile

from .clirun import Ran, qdd
from .realtime import RELAXED

ROOT = Path(__file__).resolve().parent.parent
QDD = [sys.executable, "-m", "qdd_appliance"]
PROF = load_profile("ak60-6-servo")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _qdd(*args: str) -> Ran:
    return qdd(*args)  # in-process (tests/clirun.py)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    out = tmp_path_factory.mktemp("rec") / "run1"
    r = _qdd("record", "--lockstep", "--duration", "2", "-q", str(out))
    assert r.returncode == 0, r.stderr
    assert "recorded 2102 rows (0 dropped)" in r.stderr  # 2 s after boot, then the fade
    yield out


def test_can_log_reads_back_and_ends_at_zero_current(recording: Path) -> None:
    msgs = list(can.LogReader(str(recording / "can.asc")))
    assert len(msgs) > 1000
    commands = [CanFrame(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in msgs
                if m.arbitration_id >> 8 < 7]
    statuses = [m for m in msgs if m.arbitration_id == 0x2968]
    assert commands and statuses
    last = protocol.decode_command(PROF, commands[-1])
    assert isinstance(last, protocol.ServoCommand)
    assert last.packet is protocol.ServoPacket.CURRENT and last.value == 0.0


def test_state_csv_has_the_documented_header_and_a_row_per_tick(recording: Path) -> None:
    with (recording / "state.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    with (recording / "state.csv").open() as fh:
        assert fh.readline().strip() == ",".join(COLUMNS)
    assert len(rows) == 2102  # 2 s at 1 kHz after the boot, then the 0.1 s fade-out
    t = [float(r["t_s"]) for r in rows]
    assert t[0] == 0.0 and all(b > a for a, b in itertools.pairwise(t))
    assert t[-1] == pytest.approx(2.101, abs=1e-6)  # the first tick is 1 ms after the boot
    assert [r["phase"] for r in rows][:2] == ["STANDBY", "STANDBY"]  # auto-arm waits
    # the sim config's surface sits at 12 mm (issue 13's porcine preset): contact within 2 s
    assert {r["phase"] for r in rows} == {"STANDBY", "ARMED", "IN_CONTACT", "RELEASING"}
    assert all(float(r["setpoint_n"]) == 5.0 for r in rows)
    assert float(rows[0]["position_mm"]) == pytest.approx(2.0, abs=0.3)
    assert rows[0]["force_ft_n"] == ""  # no FT300 sample in the first millisecond
    assert any(r["force_ft_n"] != "" for r in rows)
    cols = read_state(recording)
    assert len(cols["t_s"]) == 2102 and not math.isnan(cols["temperature_c"][-1])


def test_meta_and_config_copy(recording: Path) -> None:
    meta = json.loads((recording / "meta.json").read_text())
    assert meta["rows"] == 2102 and meta["rows_dropped"] == 0
    assert meta["exit_code"] == 0 and meta["exit_reason"] == "duration reached"
    assert meta["can_log"] == "can.asc" and meta["profile"] == "ak60-6-servo"
    assert (recording / "config.toml").read_text() == (ROOT / "configs/sim.toml").read_text()
    assert meta["events_file"] == "events.log" and meta["events"] >= 3


def test_record_keeps_the_events(recording: Path) -> None:
    lines = (recording / "events.log").read_text().splitlines()
    assert lines[0].startswith("event #0 t=") and "BOOT -> STANDBY" in lines[0]
    assert any("-> IN_CONTACT" in line for line in lines)  # the surface is reached in 2 s
    assert lines[-1].endswith(lines[-1].split(": ")[-1]) and "-> STANDBY" in lines[-1]


def test_plot_writes_a_png(recording: Path, tmp_path: Path) -> None:
    r = _qdd("plot", str(recording))
    assert r.returncode == 0, r.stderr
    png = recording / "plot.png"
    assert png.read_bytes()[:8] == PNG_SIGNATURE and png.stat().st_size > 10_000
    other = tmp_path / "elsewhere.png"
    r = _qdd("plot", str(recording), "--out", str(other))
    assert r.returncode == 0, r.stderr
    assert other.read_bytes()[:8] == PNG_SIGNATURE


def test_record_refuses_to_overwrite_a_recording(recording: Path) -> None:
    r = _qdd("record", "--lockstep", "--duration", "0.1", "-q", str(recording))
    assert r.returncode == 2
    assert "already holds a recording" in r.stderr and "--overwrite" in r.stderr


def test_plot_of_something_that_is_not_a_recording(tmp_path: Path) -> None:
    r = _qdd("plot", str(tmp_path))
    assert r.returncode == 2
    assert "not a recording" in r.stderr
    (tmp_path / "state.csv").write_text("t_s,phase\n0.0,approach\n")
    with pytest.raises(RecordingError, match="lacks the columns setpoint_n"):
        read_state(tmp_path)


def test_record_in_blf(tmp_path: Path) -> None:
    out = tmp_path / "blf"
    r = _qdd("record", "--lockstep", "--duration", "0.2", "-q", "--can-format", "blf",
             str(out))
    assert r.returncode == 0, r.stderr
    msgs = list(can.LogReader(str(out / "can.blf")))
    assert len(msgs) > 100
    last_cmd = [m for m in msgs if m.arbitration_id >> 8 < 7][-1]
    assert bytes(last_cmd.data) == b"\x00\x00\x00\x00"


def test_real_time_record_is_written_by_the_main_thread(tmp_path: Path) -> None:
    out = tmp_path / "rt"
    # about the recording, not timing: at 250 Hz a slow, loaded machine holds the loop
    r = _qdd("record", "--duration", "1", "-q", *RELAXED, "--set", "control.rate_hz=250",
             "--set", "control.fallback_rates_hz=", str(out))
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "meta.json").read_text())
    assert meta["clock"] == "monotonic" and meta["rows_dropped"] == 0
    assert meta["rows"] > 0 and meta["first_row_unix"] >= meta["started_unix"]
    cols = read_state(out)
    assert len(cols["t_s"]) == meta["rows"]
    commands = [m for m in can.LogReader(str(out / "can.asc")) if m.arbitration_id >> 8 < 7]
    assert bytes(commands[-1].data) == b"\x00\x00\x00\x00"


# --- the recorder on its own -----------------------------------------------------------


def _stub_app() -> Any:
    st = MotorStatus(104, 0.5, 0.1, 1.0, 30.0, 0)
    est = SimpleNamespace(force_n=4.5, measured_force_n=math.nan)
    record = SimpleNamespace(status=st, estimate=est)  # the tick's record (safety/record.py)
    snap = SimpleNamespace(phase="contact", setpoint_n=5.0, current_a=1.25, record=record)
    return SimpleNamespace(snapshot=snap,
                           cfg=SimpleNamespace(geometry=SimpleNamespace(pulley_radius_m=0.05)))


def test_recorder_buffer_is_bounded_and_counts_what_it_drops(tmp_path: Path) -> None:
    rec = StateRecorder(tmp_path / "s.csv", capacity=5)
    rec.attach(_stub_app())
    for i in range(8):
        rec.on_tick(10.0 + i * 0.001)  # no flush: the loop never writes in real time
    assert rec.written == 0 and rec.dropped == 3
    rec.close()
    rows = list(csv.reader((tmp_path / "s.csv").open()))
    assert rows[0] == list(COLUMNS) and len(rows) == 6
    assert rows[1] == ["0.000000", "contact", "5.000", "4.5000", "", "25.0000", "5.000",
                       "1.2500", "1.000", "30.0"]


def test_recorder_in_lockstep_writes_in_chunks(tmp_path: Path) -> None:
    rec = StateRecorder(tmp_path / "s.csv", capacity=5, chunk=4)
    rec.attach(_stub_app())
    for i in range(10):
        rec.on_tick(i * 0.001)
    assert rec.dropped == 0 and rec.written == 8
    rec.close()
    assert rec.written == 10
