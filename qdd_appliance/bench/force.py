"""``qdd bench force``: the paper's protocol on the plant, paper vs appliance, side by side.

Scenarios: breathing (targets 2.5, 5, 10, 15 N x trials x 8 s), the sudden 20 mm
movement at 5 N, static contact (no motion), and the trajectory scan along the
printed back at 1 and 2 cm/s while breathing (5 N). Tissues: porcine and the
gellan phantom. Roles: ``paper`` (the paper's PID at 142.8 Hz on FT300 feedback),
``arm-pid`` / ``arm-admittance`` (the paper's arm-only baselines on a rigid tool),
``default`` (the appliance's default at its rate) and ``sensorless`` (the same
without the FT300). Every case reports the true contact force (what the patient
feels: ``mean_n``, ``rmse_n`` ...) and the FT300's view of it (``measured``, which
is how the paper measured), next to the paper's published figures.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from ..config.app import AppConfig
from ..config.schema import Controller, Feedback
from ..control.paper import PAPER_RATE_HZ
from ..plant.arm import ARM_ADMITTANCE_RATE_HZ, ARM_PID_RATE_HZ
from ..plant.params import PlantParams
from ..plant.tissue import with_tissue
from ..protocol.profiles import FirmwareProfile
from .trial import Case, Metrics, TrialResult, disturbance_of, run_trial

TARGETS = (2.5, 5.0, 10.0, 15.0)
#: The paper's end-effector results: mean, RMSE, % time above 150 % of target.
PAPER_BREATHING = {2.5: (2.50, 0.61, 2.65), 5.0: (5.01, 0.77, 0.00), 10.0: (9.56, 1.09, 0.00),
                   15.0: (14.99, 0.86, 0.00)}
PAPER_SUDDEN = {"min_n": 0.96, "max_n": 13.94}
#: The paper's arm-only (baseline B, PID at 100 Hz) results.
PAPER_ARM_BREATHING = {2.5: (2.20, 2.09, 15.29), 5.0: (4.94, 4.30, 21.33),
                       10.0: (9.97, 5.43, 23.21), 15.0: (14.96, 6.99, 16.95)}
PAPER_ARM_SUDDEN = {"min_n": 0.12, "max_n": 28.57}
SCENARIOS = ("breathing", "sudden", "static", "scan")
SCAN_SPEEDS_M_S = (0.01, 0.02)
SCAN_TARGET_N = 5.0
PERTURBATIONS: dict[str, dict[str, float]] = {
    "friction +25%": {"gearbox_coulomb_n": 1.25, "rail_coulomb_n": 1.25},
    "friction -25%": {"gearbox_coulomb_n": 0.75, "rail_coulomb_n": 0.75},
    "K_t +10%": {"torque_constant_nm_per_a": 1.10},
    "K_t -10%": {"torque_constant_nm_per_a": 0.90},
    "tissue stiffness x0.5": {"tissue_stiffness": 0.5},
    "tissue stiffness x2": {"tissue_stiffness": 2.0},
    "probe mass +20%": {"probe_mass_kg": 1.20},
    "probe mass -20%": {"probe_mass_kg": 0.80},
}


@dataclass(frozen=True, slots=True)
class CaseSummary:
    scenario: str
    target_n: float
    role: str
    tissue: str
    speed_m_s: float
    controller: str
    rate_hz: float
    trials: int
    mean_n: float
    rmse_n: float
    pct_over_150: float
    min_n: float
    max_n: float
    measured: dict[str, float]
    estimator_rmse_n: float
    plant: str
    paper: dict[str, float] | None
    exits: list[str]

    def as_json(self) -> dict[str, Any]:
        return asdict(self)


def summarise(results: list[TrialResult], plant_label: str) -> CaseSummary:
    """One case's row: the trials' metrics averaged (min and max over them), as the paper
    reported its n = 3."""
    c = results[0].case

    def agg(ms: list[Metrics]) -> dict[str, float]:
        return {"mean_n": float(np.mean([m.mean_n for m in ms])),
                "rmse_n": float(np.mean([m.rmse_n for m in ms])),
                "pct_over_150": float(np.mean([m.pct_over_150 for m in ms])),
                "min_n": float(np.min([m.min_n for m in ms])),
                "max_n": float(np.max([m.max_n for m in ms]))}

    true = agg([r.true for r in results])
    measured = {**agg([r.measured for r in results]),
                "std_n": float(np.mean([r.measured.std_n for r in results]))}
    return CaseSummary(
        scenario=c.scenario, target_n=c.target_n, role=c.role, tissue=c.tissue,
        speed_m_s=c.speed_m_s, controller=c.name, rate_hz=c.rate_hz,
        trials=len(results), measured=measured,
        estimator_rmse_n=_nanmean([r.estimator_rmse_n for r in results]),
        plant=plant_label, paper=_paper(c) if plant_label == "nominal" else None,
        exits=sorted({r.exit_reason for r in results}), **true,
    )


def _nanmean(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _paper(c: Case) -> dict[str, float] | None:
    """The paper's published figures for this case, where it published them."""
    if c.tissue != "porcine":
        return None
    table = {"paper": PAPER_BREATHING, "arm-pid": PAPER_ARM_BREATHING}.get(c.role)
    if table is not None and c.scenario == "breathing" and c.target_n in table:
        m, r, p = table[c.target_n]
        return {"mean_n": m, "rmse_n": r, "pct_over_150": p}
    if c.scenario == "sudden" and c.role in ("paper", "arm-pid"):
        return dict(PAPER_SUDDEN if c.role == "paper" else PAPER_ARM_SUDDEN)
    return None


def _roles(cfg: AppConfig, scenario: str, target: float, tissue: str, speed: float,
           seeds: range, params: PlantParams) -> Iterator[list[Case]]:
    """The trials of every role in one scenario, target, tissue and speed."""
    default, rate = cfg.control.controller, cfg.control.rate_hz
    arm = "arm-admittance" if scenario == "scan" else "arm-pid"
    roles: tuple[tuple[str, Controller | Literal["arm"], Feedback, float], ...] = (
        ("paper", "paper", "fused", PAPER_RATE_HZ), (arm, "arm", "fused", 0.0),
        ("default", default, "fused", rate), ("sensorless", default, "sensorless", rate))
    for role, controller, feedback, hz in roles:
        if role == "arm-pid":
            hz = ARM_PID_RATE_HZ
        elif role == "arm-admittance":
            hz = ARM_ADMITTANCE_RATE_HZ
        yield [Case(scenario, target, controller, feedback, hz, s, params, role=role,
                    tissue=tissue, speed_m_s=speed) for s in seeds]


def plan(cfg: AppConfig, *, scenario: str, trials: int, perturb: bool,
         params: PlantParams, tissue: str = "porcine",
         targets: tuple[float, ...] = TARGETS) -> Iterator[tuple[str, list[Case]]]:
    """The cases of one run, grouped: (plant label, the trials of one case); ``targets``:
    the breathing and static targets (the sudden movement and the scan have their own)."""
    seeds = range(1, trials + 1)
    tissue_params = with_tissue(params, tissue)
    targets = (5.0,) if scenario == "sudden" else targets
    if perturb:
        default = cfg.control.controller
        for label, factors in PERTURBATIONS.items():
            pp = tissue_params.scaled(**factors)
            for t in targets:
                yield label, [Case(scenario, t, default, "fused", cfg.control.rate_hz, s, pp,
                                   role="default", tissue=tissue) for s in seeds]
        return
    if scenario == "scan":
        for speed in SCAN_SPEEDS_M_S:
            for cases in _roles(cfg, scenario, SCAN_TARGET_N, tissue, speed, seeds,
                                tissue_params):
                yield "nominal", cases
        return
    for t in targets:
        for cases in _roles(cfg, scenario, t, tissue, 0.0, seeds, tissue_params):
            yield "nominal", cases


def run_bench(cfg: AppConfig, profile: FirmwareProfile, *, scenario: str = "breathing",
              tissue: str = "porcine", trials: int = 3, perturb: bool = False,
              progress: Callable[[int], None] | None = None,
              keep: list[TrialResult] | None = None,
              targets: tuple[float, ...] = TARGETS) -> list[CaseSummary]:
    params = cfg.sim.params
    out: list[CaseSummary] = []
    for label, cases in plan(cfg, scenario=scenario, trials=trials, perturb=perturb,
                             params=params, tissue=tissue, targets=targets):
        results = []
        for case in cases:
            results.append(run_trial(cfg, profile, case))
            if progress is not None:
                progress(1)
        if keep is not None:
            keep.extend(results)
        out.append(summarise(results, label))
    return out


def count_trials(cfg: AppConfig, *, scenario: str, trials: int, perturb: bool,
                 tissue: str = "porcine", targets: tuple[float, ...] = TARGETS) -> int:
    return sum(len(c) for _, c in plan(cfg, scenario=scenario, trials=trials, perturb=perturb,
                                       params=cfg.sim.params, tissue=tissue, targets=targets))


def table(rows: list[CaseSummary]) -> str:
    head = (f"{'plant':<22} {'scenario':<9} {'tissue':<7} {'cm/s':>4} {'target':>6} "
            f"{'controller':<18} {'Hz':>6} "
            f"{'mean':>6} {'RMSE':>6} {'>150%':>6} {'min':>6} {'max':>6} | "
            f"{'FT RMSE':>7} {'est RMSE':>8} | {'paper mean/RMSE/>150% (min-max)':<30}")
    lines = [head, "-" * len(head)]
    for r in rows:
        paper = ""
        if r.paper and "rmse_n" in r.paper:
            pp = r.paper
            paper = f"{pp['mean_n']:.2f} / {pp['rmse_n']:.2f} / {pp['pct_over_150']:.2f}"
        elif r.paper:
            paper = f"({r.paper['min_n']:.2f} - {r.paper['max_n']:.2f})"
        lines.append(
            f"{r.plant:<22} {r.scenario:<9} {r.tissue:<7} {100 * r.speed_m_s:>4.0f} "
            f"{r.target_n:>6.1f} {r.controller:<18} "
            f"{r.rate_hz:>6.1f} {r.mean_n:>6.2f} {r.rmse_n:>6.2f} {r.pct_over_150:>6.2f} "
            f"{r.min_n:>6.2f} {r.max_n:>6.2f} | {r.measured['rmse_n']:>7.2f} "
            f"{r.estimator_rmse_n:>8.2f} | {paper}")
    return "\n".join(lines)


def _surface(ax: Any, r: TrialResult) -> None:
    """The surface's motion (mm) on a second axis: what the force is tracking against."""
    motion = disturbance_of(r.case)
    twin = ax.twinx()
    twin.plot(r.t - r.t[0], [1e3 * motion(float(t)) for t in r.t], color="0.6", lw=0.8,
              label="surface motion")
    twin.set_ylabel("surface (mm)", color="0.4")
    twin.legend(fontsize=7, loc="lower right")


def plot(results: list[TrialResult], directory: str) -> list[str]:
    """PNG force-tracking plots in the style of the paper's figures (first trial of each)."""
    import matplotlib

    matplotlib.use("Agg")
    from pathlib import Path

    import matplotlib.pyplot as plt

    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple[str, float, str, float], list[TrialResult]] = {}
    for r in results:
        c = r.case
        if c.seed == 1:
            groups.setdefault((c.scenario, c.target_n, c.tissue, c.speed_m_s), []).append(r)
    written = []
    for (scenario, target, tissue, speed), rs in groups.items():
        fig, ax = plt.subplots(figsize=(8, 3.5))
        drawn = [r for r in rs if len(r.t)]  # one that tripped before the window: nothing
        for r in drawn:
            t0 = r.t[0]
            line, = ax.plot(r.t - t0, r.true_force, lw=1,
                            label=f"{r.case.name}: true, RMSE {r.true.rmse_n:.2f} N")
            in_window = r.ft_t >= t0
            if not in_window.any() or math.isnan(r.measured.rmse_n):
                continue  # no FT300 in this rig (sensorless): nothing measured to draw
            ax.plot(r.ft_t[in_window] - t0, r.ft_force[in_window], lw=0.6, ls="--",
                    color=line.get_color(), alpha=0.7,
                    label=f"{r.case.name}: FT300, RMSE {r.measured.rmse_n:.2f} N")
        ax.axhline(target, color="k", ls="--", lw=0.8, label="target")
        ax.axhline(1.5 * target, color="r", ls=":", lw=0.8, label="150 % target")
        if drawn:
            _surface(ax, drawn[0])
        ax.set_xlabel("time (s)")
        ax.set_ylabel("contact force (N)")
        ax.set_title(f"{scenario}, {tissue}, target {target:g} N"
                     + (f", {100 * speed:g} cm/s" if speed else ""))
        ax.legend(fontsize=7, loc="upper right")
        fig.tight_layout()
        speed_part = f"-{100 * speed:g}cms" if speed else ""
        path = out_dir / f"force-{scenario}-{tissue}-{target:g}N{speed_part}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(str(path))
    return written

