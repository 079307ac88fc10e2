"""Recordings: the CAN traffic and the appliance's state at full loop rate, in one folder.

A recording directory holds

- ``state.csv``: one row per control tick, columns :data:`COLUMNS` (README.md,
  "Recordings", documents each); an empty field is a value that does not exist yet
  (no FT300 sample, no motor status);
- ``can.asc`` (or ``can.blf``): every CAN frame, readable with ``can.LogReader``;
- ``events.log``: the state machine's events, as ``qdd run`` prints them;
- ``meta.json``: what was run (config, overrides, profile, rate, clock), the exit
  reason and code, rows written and dropped, and the wall-clock time of the first
  row, to line the CSV up with the CAN log;
- ``config.toml``: a copy of the configuration file the run read.

:class:`StateRecorder` never does I/O on the control loop in real time: ``on_tick``
appends one tuple to a bounded buffer (dropping, and counting, when it is full);
``flush`` formats and writes, from the main thread. In lockstep (no deadlines) it
writes from the loop every ``chunk`` rows instead.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from ..appliance.core import Appliance
from ..errors import ConfigError

COLUMNS = ("t_s", "phase", "setpoint_n", "force_est_n", "force_ft_n", "position_mm",
           "velocity_mm_s", "current_a", "current_meas_a", "temperature_c")
#: a last column only where a plant knows it (qdd rig protocol on the virtual plant)
TRUE_FORCE = "force_true_n"
STATE_FILE = "state.csv"
EVENTS_FILE = "events.log"  # the state machine's events, one line each (qdd record)
META_FILE = "meta.json"
CONFIG_FILE = "config.toml"
CAN_FORMATS = ("asc", "blf")
FORMAT = "qdd-recording/1"

# t, phase, setpoint, force_est, force_ft, position_rad, velocity_rad_s, current_cmd,
# current_meas, temperature, true force: raw values, converted and formatted in flush().
Row = tuple[float, str, float, float, float, float, float, float, float, float, float]
_DECIMALS = (6, None, 3, 4, 4, 4, 3, 4, 3, 1, 4)


class RecordingError(ConfigError):
    """A recording directory cannot be written, or is not a recording."""

    code = "recording"


def can_log_name(fmt: str) -> str:
    return f"can.{fmt}"


def prepare_dir(out_dir: Path, *, overwrite: bool) -> None:
    """Create ``out_dir``; refuse one that already holds a recording unless ``overwrite``."""
    if (out_dir / STATE_FILE).exists() and not overwrite:
        raise RecordingError("already holds a recording (use --overwrite)", source=str(out_dir))
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"cannot create: {exc}", source=str(out_dir)) from exc


class StateRecorder:
    """Writes one CSV row per control tick (see the module docstring)."""

    def __init__(self, path: Path, *, capacity: int = 60_000,
                 chunk: int | None = None, true_force: bool = False) -> None:
        """``true_force``: a last column, :data:`TRUE_FORCE`, read from :attr:`truth`
        (set by whoever holds the plant) at every tick."""
        try:
            self._file: TextIO = path.open("w", newline="", encoding="utf-8")
        except OSError as exc:
            raise RecordingError(f"cannot write: {exc}", source=str(path)) from exc
        self.path = path
        self.capacity = capacity
        self.chunk = chunk  # lockstep: write from the loop every `chunk` rows
        self.written = 0
        self.dropped = 0
        self.t0_unix: float | None = None  # wall-clock time of the first row
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._width = len(COLUMNS) + (1 if true_force else 0)
        self._writer.writerow((*COLUMNS, TRUE_FORCE)[:self._width])
        self.truth: Callable[[], float] | None = None
        self._rows: deque[Row] = deque()
        self._t0: float | None = None
        self._app: Appliance | None = None
        self._r_mm = 0.0

    def attach(self, app: Appliance) -> None:
        self._app = app
        self._r_mm = app.cfg.geometry.pulley_radius_m * 1000.0

    def on_tick(self, now: float) -> None:
        """On the control loop: one tuple into the buffer, no I/O (except lockstep chunks)."""
        app, snap = self._app, self._app.snapshot if self._app is not None else None
        if app is None or snap is None:
            return
        if len(self._rows) >= (self.chunk or self.capacity):
            if self.chunk is None:
                self.dropped += 1
                return
            self.flush()
        if self._t0 is None:
            self._t0, self.t0_unix = now, time.time()
        rec = snap.record  # the tick's record: the status and the estimate it acted on
        st, est = (rec.status, rec.estimate) if rec is not None else (None, None)
        nan = math.nan
        truth = self.truth
        self._rows.append((
            now - self._t0, snap.phase, snap.setpoint_n,
            est.force_n if est is not None else nan,
            est.measured_force_n if est is not None else nan,
            st.position_rad if st is not None else nan,
            st.velocity_rad_s if st is not None else nan,
            snap.current_a,
            st.current_a if st is not None else nan,
            st.temperature_c if st is not None else nan,
            truth() if truth is not None else nan,
        ))

    def flush(self) -> None:
        """Write every buffered row (main thread in real time)."""
        rows = self._rows
        out: list[list[str]] = []
        width = self._width
        while rows:
            t, phase, sp, fe, ff, pos, vel, cur, cur_m, temp, true = rows.popleft()
            out.append(format_row((t, phase, sp, fe, ff, pos * self._r_mm, vel * self._r_mm,
                                   cur, cur_m, temp, true)[:width]))
        if out:
            try:
                self._writer.writerows(out)
                self._file.flush()
            except OSError as exc:
                raise RecordingError(f"cannot write: {exc}", source=str(self.path)) from exc
            self.written += len(out)

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self._file.close()


def format_row(values: Sequence[float | str]) -> list[str]:
    """One row of :data:`COLUMNS` (then :data:`TRUE_FORCE`) in their units, as CSV cells:
    each column's decimals, an empty cell where the value does not exist (NaN)."""
    return [_fmt(v, d) for v, d in zip(values, _DECIMALS[:len(values)], strict=True)]


def _fmt(value: float | str, decimals: int | None) -> str:
    if isinstance(value, str):
        return value
    if not math.isfinite(value):
        return ""
    return f"{value:.{decimals}f}"


def write_meta(out_dir: Path, meta: dict[str, Any]) -> None:
    (out_dir / META_FILE).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")


def copy_config(out_dir: Path, source: str) -> None:
    src = Path(source)
    if src.is_file():
        shutil.copyfile(src, out_dir / CONFIG_FILE)


# --- reading and plotting --------------------------------------------------------------


def read_state(rec_dir: Path) -> dict[str, list[Any]]:
    """The CSV's columns: ``phase`` as strings, the rest as floats (nan where empty);
    :data:`TRUE_FORCE` too where the recording has it."""
    path = rec_dir / STATE_FILE if rec_dir.is_dir() else rec_dir
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = list(reader)
    except OSError as exc:
        raise RecordingError(f"not a recording: cannot read {STATE_FILE}: {exc}",
                             source=str(rec_dir)) from exc
    missing = [c for c in COLUMNS if header is None or c not in header]
    if missing:
        raise RecordingError(f"{STATE_FILE} lacks the columns {', '.join(missing)}",
                             source=str(rec_dir))
    assert header is not None
    names = (*COLUMNS, TRUE_FORCE) if TRUE_FORCE in header else COLUMNS
    cols: dict[str, list[Any]] = {c: [] for c in names}
    where = {c: header.index(c) for c in names}
    for n, row in enumerate(rows, start=2):
        try:
            for c in names:
                cell = row[where[c]]
                cols[c].append(cell if c == "phase" else (float(cell) if cell else math.nan))
        except (IndexError, ValueError) as exc:
            raise RecordingError(f"{STATE_FILE} line {n} is malformed: {exc}",
                                 source=str(rec_dir)) from exc
    return cols


def _title(rec_dir: Path) -> str:
    """The recording's name, and what ran: controller, target force, feedback (meta.json)."""
    try:
        meta = json.loads((rec_dir / META_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return f"qdd recording {rec_dir.name}"
    parts = [f"controller {meta.get('controller', '?')}"]
    if isinstance(meta.get("force_n"), int | float):
        parts.append(f"target {meta['force_n']:g} N")
    parts.append(f"feedback {meta.get('feedback', '?')}")
    return f"qdd recording {rec_dir.name}: " + ", ".join(parts)


def plot_recording(rec_dir: Path, out: Path) -> Path:
    """Force (estimated, FT300, setpoint), position, current and phase over time, as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = read_state(rec_dir)
    if not cols["t_s"]:
        raise RecordingError(f"{STATE_FILE} has no rows", source=str(rec_dir))
    t = cols["t_s"]
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(11, 9),
                             gridspec_kw={"height_ratios": [3, 2, 2, 1]})
    ax_f, ax_x, ax_i, ax_p = axes
    ax_f.plot(t, cols["force_est_n"], lw=1.0, label="estimated")
    ax_f.plot(t, cols["force_ft_n"], lw=0.8, alpha=0.7, label="FT300")
    if TRUE_FORCE in cols:
        ax_f.plot(t, cols[TRUE_FORCE], lw=0.8, label="true (plant)")
    ax_f.plot(t, cols["setpoint_n"], "k--", lw=1.0, label="setpoint")
    ax_f.set_ylabel("force (N)")
    ax_f.legend(loc="upper right")
    ax_x.plot(t, cols["position_mm"], lw=1.0)
    ax_x.set_ylabel("position (mm)")
    ax_i.plot(t, cols["current_a"], lw=0.8, label="commanded")
    ax_i.plot(t, cols["current_meas_a"], lw=0.8, alpha=0.7, label="measured")
    ax_i.set_ylabel("current (A)")
    ax_i.legend(loc="upper right")
    names = list(dict.fromkeys(cols["phase"]))
    ax_p.step(t, [names.index(p) for p in cols["phase"]], where="post")
    ax_p.set_yticks(range(len(names)), names)
    ax_p.set_ylabel("phase")
    ax_p.set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(_title(rec_dir))
    fig.tight_layout()
    try:
        fig.savefig(out, format="png", dpi=100)
    except OSError as exc:
        raise RecordingError(f"cannot write the plot: {exc}", source=str(out)) from exc
    finally:
        plt.close(fig)
    return out


__all__ = ["CAN_FORMATS", "COLUMNS", "EVENTS_FILE", "STATE_FILE", "TRUE_FORCE",
           "RecordingError", "StateRecorder", "can_log_name", "copy_config", "format_row",
           "plot_recording", "prepare_dir", "read_state", "write_meta"]
