"""Issue 13's calibration screen (fourth pass): the paper's controller on plant variants.

Usage (from the repository root, lockstep, deterministic per seed):

    PYTHONPATH=. python docs/calibscreen.py --seeds 1 --targets 2.5,5,10,15 --sudden \
        --relax-crosscheck "motor_damping_nm_s_per_rad=0.0005" "..."

Each positional argument is one plant variant: comma-separated ``field=value`` changes
applied after the porcine preset (``nominal`` = no change). Prints, per variant, the
FT300-measured RMSE at each breathing target with the true RMSE in brackets, the FT300
means, the sudden 5 N FT300 min-max and every exit reason that is not "duration reached".
``--model-matches`` sets the appliance's [model] motor damping to the plant's (what
``qdd calibrate friction`` would measure); ``--role default|sensorless`` runs the
appliance's own controller instead of the paper's.
Not part of the package: a script the plant-model document cites.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

from qdd_appliance.bench.trial import Case, placed, run_trial
from qdd_appliance.cli.common import load
from qdd_appliance.config.schema import Feedback
from qdd_appliance.control.paper import PAPER_RATE_HZ
from qdd_appliance.plant.tissue import with_tissue


def _changes(spec: str) -> dict[str, Any]:
    if spec == "nominal":
        return {}
    out: dict[str, Any] = {}
    for item in spec.split(","):
        k, v = item.split("=")
        out[k.strip()] = float(v)
    return out


def _one(job: tuple[str, str, float, int, int, str, bool, float]
         ) -> tuple[str, str, float, int, Any]:
    spec, scenario, target, seed, relax, role, matched, start_in = job
    cfg, profile = load("configs/sim.toml", ())
    if relax:  # the current-vs-FT300 cross-check at its ceiling (its model assumes b_m)
        cfg = replace(cfg, safety=replace(cfg.safety, ft_disagree_n=20.0))
    if relax > 1:  # and the speed and force-rate interlocks at their ceilings
        cfg = replace(cfg, safety=replace(cfg.safety, velocity_limit_m_s=0.5,
                                          force_rate_limit_n_s=2000.0))
    params = replace(with_tissue(cfg.sim.params, "porcine"), **_changes(spec))
    if start_in > 0:  # start the probe start_in m into the tissue: no approach
        params = replace(params, start_position_m=placed(params, target).surface_m + start_in)
    if matched:  # the appliance's [model] damping as `qdd calibrate friction` would find it
        cfg = replace(cfg, model=replace(
            cfg.model, motor_damping_nm_s_per_rad=params.motor_damping_nm_s_per_rad))
    if role == "paper":
        case = Case(scenario, target, "paper", "fused", PAPER_RATE_HZ, seed, params,
                    role="paper")
    else:
        fb: Feedback = "sensorless" if role == "sensorless" else "fused"
        case = Case(scenario, target, cfg.control.controller, fb, cfg.control.rate_hz, seed,
                    params, role=role)
    r = run_trial(cfg, profile, case)
    return spec, scenario, target, seed, (r.measured, r.true, r.exit_reason)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("variants", nargs="+")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--targets", default="2.5,5,10,15")
    ap.add_argument("--sudden", action="store_true")
    ap.add_argument("--relax-crosscheck", action="store_true")
    ap.add_argument("--loose-safety", action="store_true",
                    help="also the speed and force-rate limits at their ceilings")
    ap.add_argument("--role", default="paper")
    ap.add_argument("--model-matches", action="store_true",
                    help="the appliance's [model] motor damping = the plant's")
    ap.add_argument("--start-in", type=float, default=0.0,
                    help="start the probe this far (m) into the tissue (skips the approach)")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    targets = [float(t) for t in a.targets.split(",") if t]
    jobs = [(v, "breathing", t, s, a.relax_crosscheck + a.loose_safety, a.role, a.model_matches,
             a.start_in)
            for v in a.variants for t in targets for s in seeds]
    jobs += [(v, "sudden", 5.0, s, a.relax_crosscheck + a.loose_safety, a.role, a.model_matches,
             a.start_in)
             for v in a.variants for s in seeds] if a.sudden else []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as ex:
        res = list(ex.map(_one, jobs))
    for v in a.variants:
        rm, rt, mean, exits = [], [], [], set()
        for t in targets:
            rows = [r[4] for r in res if r[0] == v and r[1] == "breathing" and r[2] == t]
            rm.append(_avg([m.rmse_n for m, _, _ in rows]))
            rt.append(_avg([tr.rmse_n for _, tr, _ in rows]))
            mean.append(_avg([m.mean_n for m, _, _ in rows]))
            exits |= {e for _, _, e in rows if e != "duration reached"}
        line = (f"{v}: FT {_cells(rm)} (true {_cells(rt)}) mean {_cells(mean)}")
        if a.sudden:
            rows = [r[4] for r in res if r[0] == v and r[1] == "sudden"]
            line += (f" sudden {_avg([m.min_n for m, _, _ in rows]):.2f}-"
                     f"{_avg([m.max_n for m, _, _ in rows]):.2f}")
            exits |= {e for _, _, e in rows if e != "duration reached"}
        print(line + (f" exits: {sorted(exits)}" if exits else ""), flush=True)
    print(f"seeds {seeds}, role {a.role}, cross-check relaxed {a.relax_crosscheck}, "
          f"loose safety {a.loose_safety}, "
          f"model matches {a.model_matches}, start in {a.start_in} m, "
          f"{time.perf_counter() - t0:.0f} s wall", file=sys.stderr)


def _cells(xs: list[float]) -> str:
    return " / ".join(f"{x:.2f}" for x in xs)


def _avg(xs: list[float]) -> float:
    finite = [x for x in xs if math.isfinite(x)]
    return sum(finite) / len(finite) if finite else math.nan


if __name__ == "__main__":
    main()
