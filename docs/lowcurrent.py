"""Issue 13, fifth pass: how long the paper's commanded current stays near zero.

Usage (from the repository root, lockstep, seed 1, a few seconds):

    PYTHONPATH=. python docs/lowcurrent.py [THRESHOLD_A]

The paper's controller on the nominal porcine plant (cross-check relaxed, as
``docs/calibscreen.py --relax-crosscheck``), breathing at each target: the share of
substeps in the measured window whose commanded current is below ``THRESHOLD_A`` (0.1 A:
VESC's ``cc_min_current``, below which its firmware releases the motor), how many such
episodes and how long they last. Runs the reference substep (``fastloop._reference``,
bit-identical to the fast loop). Not part of the package: a script the plant-model document cites
(``docs/plant-model.md``, "The fifth pass").
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from qdd_appliance.bench.trial import MOTION_START_S, TRIAL_S, Case, run_trial
from qdd_appliance.cli.common import load
from qdd_appliance.control.paper import PAPER_RATE_HZ
from qdd_appliance.plant import fastloop, physics
from qdd_appliance.plant.tissue import with_tissue

_substep = physics.Physics.substep
_runs: list[int] = []  # episode lengths in substeps; the last one may still be open
_count = [0, 0]  # substeps watched, substeps below the threshold
_threshold = [0.1]


def _watched(self: physics.Physics, h: float, i_ref: float) -> None:
    if MOTION_START_S <= self.state.t < MOTION_START_S + TRIAL_S:  # the window
        _count[0] += 1
        if abs(i_ref) < _threshold[0]:
            _count[1] += 1
            if _runs and _runs[-1] < 0:
                _runs[-1] -= 1
            else:
                _runs.append(-1)
        elif _runs and _runs[-1] < 0:
            _runs[-1] = -_runs[-1]
    _substep(self, h, i_ref)


def _reference(ph: physics.Physics, t_end: float, t_event: float,
               current_ref: Callable[[physics.PlantState], float], sensor: Any = None,
               heat_c: float = 0.0, firmware: Any = None) -> int:
    s, h = ph.state, ph.p.substep_s
    if s.t + h > t_end + 1e-12:
        return 0
    return fastloop._reference(ph, t_end + 1e-12, t_event, current_ref, sensor, heat_c)


def main() -> None:
    _threshold[0] = float(sys.argv[1]) if len(sys.argv) > 1 else 0.1
    physics.Physics.substep = _watched  # type: ignore[method-assign]
    fastloop.run_until = _reference
    cfg, profile = load("configs/sim.toml", ())
    cfg = replace(cfg, safety=replace(cfg.safety, ft_disagree_n=20.0))
    params = with_tissue(cfg.sim.params, "porcine")
    ms = params.substep_s * 1e3
    for target in (2.5, 5.0, 10.0, 15.0):
        _runs.clear()
        _count[:] = [0, 0]
        r = run_trial(cfg, profile, Case("breathing", target, "paper", "fused", PAPER_RATE_HZ,
                                         1, params, role="paper"))
        runs = [abs(n) for n in _runs]
        print(f"{target:4} N: |i| < {_threshold[0]} A for {_count[1] / _count[0]:.3f} of the "
              f"time, {len(runs)} episodes, mean {ms * sum(runs) / max(len(runs), 1):.1f} ms, "
              f"longest {ms * max(runs, default=0):.1f} ms ({r.exit_reason})")


if __name__ == "__main__":
    main()
