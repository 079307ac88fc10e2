"""``qdd bench force --centring``: the travel centring (control/centring.py) on the cases
that reach the rail's end stops, off and on: the trajectory scan at 1 and 2 cm/s (5 N)
and breathing at 15 N on a tissue half as stiff. Each row has the plant's end-stop
contact (time on a stop, deepest penetration) and the true contact force's RMSE; with
centring on, the simulated arm (plant/centringarm.py) honours the requests."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from ..config.app import AppConfig
from ..plant.params import PlantParams
from ..protocol.profiles import FirmwareProfile
from .force import PERTURBATIONS, SCAN_SPEEDS_M_S, SCAN_TARGET_N
from .trial import Case, TrialResult, run_trial

SOFT_LABEL = "tissue stiffness x0.5"
SOFT_TARGET_N = 15.0


@dataclass(frozen=True, slots=True)
class CentringRow:
    case: str  # scan 1 cm/s | scan 2 cm/s | soft breathing
    centring: bool
    target_n: float
    trials: int
    rmse_n: float  # the true contact force's, mean over the trials
    min_n: float
    max_n: float
    endstop_s: float  # time on an end stop in the window, mean over the trials
    endstop_max_mm: float  # deepest penetration into a stop, the worst trial
    x_min_mm: float  # the probe's travel used (rail: 0 .. 52 mm), over the trials
    x_max_mm: float
    requests: int  # centring requests the arm took, the worst trial
    exits: list[str]

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def _cases(cfg: AppConfig, params: PlantParams, seeds: range
           ) -> Iterator[tuple[str, list[Case]]]:
    rate, default = cfg.control.rate_hz, cfg.control.controller
    for speed in SCAN_SPEEDS_M_S:
        yield f"scan {100 * speed:g} cm/s", [
            Case("scan", SCAN_TARGET_N, default, "fused", rate, s, params, role="default",
                 speed_m_s=speed) for s in seeds]
    soft = params.scaled(**PERTURBATIONS[SOFT_LABEL])
    yield "soft breathing", [Case("breathing", SOFT_TARGET_N, default, "fused", rate, s, soft,
                                  role="default") for s in seeds]


def count_centring(trials: int) -> int:
    return 2 * (len(SCAN_SPEEDS_M_S) + 1) * trials


def run_centring(cfg: AppConfig, profile: FirmwareProfile, *, trials: int = 1,
                 progress: Callable[[int], None] | None = None) -> list[CentringRow]:
    """Every case with centring off, then on (the same seeds)."""
    rows: list[CentringRow] = []
    for name, cases in _cases(cfg, cfg.sim.params, range(1, trials + 1)):
        for on in (False, True):
            on_cfg = replace(cfg, centring=replace(cfg.centring, enabled=on))
            results: list[TrialResult] = []
            for case in cases:
                results.append(run_trial(on_cfg, profile, case))
                if progress is not None:
                    progress(1)
            rows.append(_row(name, on, results))
    return rows


def _row(name: str, on: bool, results: list[TrialResult]) -> CentringRow:
    return CentringRow(
        case=name, centring=on, target_n=results[0].case.target_n, trials=len(results),
        rmse_n=float(np.mean([r.true.rmse_n for r in results])),
        min_n=float(np.min([r.true.min_n for r in results])),
        max_n=float(np.max([r.true.max_n for r in results])),
        endstop_s=float(np.mean([r.endstop[0] for r in results])),
        endstop_max_mm=1e3 * max(r.endstop[1] for r in results),
        x_min_mm=1e3 * min(r.travel_used[0] for r in results),
        x_max_mm=1e3 * max(r.travel_used[1] for r in results),
        requests=max(r.centring_requests for r in results),
        exits=sorted({r.exit_reason for r in results}))


def centring_table(rows: list[CentringRow]) -> str:
    head = (f"{'case':<16} {'centring':<8} {'target':>6} {'RMSE':>6} {'min':>6} {'max':>6} | "
            f"{'end stop s':>10} {'max mm':>7} | {'x mm':>11} | {'requests':>8}  exits")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.case:<16} {'on' if r.centring else 'off':<8} {r.target_n:>6.1f} "
            f"{r.rmse_n:>6.3f} {r.min_n:>6.2f} {r.max_n:>6.2f} | {r.endstop_s:>10.3f} "
            f"{r.endstop_max_mm:>7.2f} | {r.x_min_mm:>5.1f}-{r.x_max_mm:<5.1f} | "
            f"{r.requests:>8}  {', '.join(r.exits)}")
    return "\n".join(lines)


__all__ = ["CentringRow", "centring_table", "count_centring", "run_centring"]
