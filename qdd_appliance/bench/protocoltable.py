"""``qdd rig protocol``'s summary, as the paper's tables: per target, the mean and the RMSE
over the trials, the FT300's (how the paper measured) and, on the virtual plant, the true
contact force's, beside the paper's published figures where it published them. Printed
as a Markdown table and written to ``OUT/summary.csv``."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ..app.recording import RecordingError
from .force import CaseSummary

SUMMARY_FILE = "summary.csv"
CSV_COLUMNS = ("scenario", "target_n", "controller", "role", "tissue", "rate_hz", "trials",
               "ft_mean_n", "ft_rmse_n", "ft_pct_over_150", "ft_min_n", "ft_max_n",
               "true_mean_n", "true_rmse_n", "true_pct_over_150", "true_min_n",
               "true_max_n", "paper_mean_n", "paper_rmse_n", "paper_pct_over_150",
               "paper_min_n", "paper_max_n", "exits")


def _num(value: float | None, digits: int = 2) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _paper(row: CaseSummary) -> str:
    p = row.paper
    if not p:
        return ""
    if "rmse_n" in p:
        return f"{p['mean_n']:.2f} / {p['rmse_n']:.2f} / {p['pct_over_150']:.2f}"
    return f"({p['min_n']:.2f} - {p['max_n']:.2f})"


def table(rows: list[CaseSummary]) -> str:
    """The summary as a Markdown table (docs/benchmarks.md takes it as it is)."""
    head = ("| scenario | target (N) | controller | trials | FT300 mean | FT300 RMSE | "
            "true mean | true RMSE | >150 % (true) | min - max (true) | "
            "paper mean / RMSE / >150 % (min - max) | ended |")
    lines = [head, "|---|---:|---|---:|---:|---:|---:|---:|---:|---|---|---|"]
    for r in rows:
        m = r.measured
        lines.append(
            f"| {r.scenario} | {r.target_n:g} | {r.controller} @ {r.rate_hz:g} Hz | "
            f"{r.trials} | {_num(m['mean_n'])} | {_num(m['rmse_n'])} | {_num(r.mean_n)} | "
            f"{_num(r.rmse_n)} | {_num(r.pct_over_150)} | "
            f"{_num(r.min_n)} - {_num(r.max_n)} | {_paper(r)} | {'; '.join(r.exits)} |")
    return "\n".join(lines)


def csv_row(r: CaseSummary) -> list[str]:
    m, p = r.measured, r.paper or {}
    values: list[float | str | None] = [
        r.scenario, r.target_n, r.controller, r.role, r.tissue, r.rate_hz, r.trials,
        m["mean_n"], m["rmse_n"], m["pct_over_150"], m["min_n"], m["max_n"],
        r.mean_n, r.rmse_n, r.pct_over_150, r.min_n, r.max_n,
        p.get("mean_n"), p.get("rmse_n"), p.get("pct_over_150"), p.get("min_n"),
        p.get("max_n"), ";".join(r.exits)]
    return [_cell(v) for v in values]


def _cell(value: float | str | None) -> str:
    if value is None:
        return ""
    if isinstance(value, str | int):
        return str(value)
    return _num(value, 4)


def write_summary(out_dir: Path, rows: list[CaseSummary]) -> Path:
    """``OUT/summary.csv``: one row per (scenario, target), columns :data:`CSV_COLUMNS`."""
    path = out_dir / SUMMARY_FILE
    try:
        with path.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(CSV_COLUMNS)
            writer.writerows(csv_row(r) for r in rows)
    except OSError as exc:
        raise RecordingError(f"cannot write: {exc}", source=str(path)) from exc
    return path


__all__ = ["CSV_COLUMNS", "SUMMARY_FILE", "csv_row", "table", "write_summary"]
