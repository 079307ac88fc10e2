"""Issue 13, fifth pass: how much of a breathing trial's error is at the breathing frequency.

Usage (from the repository root, lockstep, seed 1, about 5 s):

    PYTHONPATH=. python docs/breathband.py [KI_SCALE [CHANGE]]

Runs the paper's controller (the appliance's current-vs-FT300 cross-check relaxed, as
``docs/calibscreen.py --relax-crosscheck``) on the nominal porcine plant at each target and
splits its force error, true and FT300-measured, into the part at the breathing frequency
(a least-squares sine and cosine at 14.6 cycles per minute, plus a constant) and the rest.
Beside it, the quasi-static loop's prediction for the breathing part, A k_s / sqrt(2) /
|1 + L| with L = K_f C(jw) k_s / (jw b), b the motor's damping at the probe (464 N s/m) and
k_s the belt and the tissue in series; with the PID (C = kp + ki / jw + kd jw) and with its
proportional term alone. ``KI_SCALE`` (a diagnostic, not a plant change: the paper's
gains are fixed) scales the published ki; ``CHANGE`` (``field=value,...``, as
``docs/calibscreen.py``'s variants) changes the plant. Not part of the package: a script the
plant-model document cites (``docs/plant-model.md``, "The fifth pass").
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np

import qdd_appliance.control.paper as paper
from qdd_appliance.bench.trial import Case, run_trial
from qdd_appliance.cli.common import load
from qdd_appliance.plant.disturbance import Breathing
from qdd_appliance.plant.tissue import with_tissue

TISSUE_N_PER_M = {2.5: 560.0, 5.0: 710.0, 10.0: 1120.0, 15.0: 1280.0}  # docs/looplinear.py
BELT_N_PER_M, FORCE_PER_AMP, DAMPING_N_S_PER_M = 2013.8, 9.70, 464.0


def band(t: np.ndarray, err: np.ndarray, w: float) -> tuple[float, float]:
    """(RMS of err's sinusoid at w, RMS of the rest), the constant removed."""
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, err, rcond=None)
    rest = err - basis @ coef
    return float(math.hypot(coef[0], coef[1]) / math.sqrt(2)), float(np.sqrt(np.mean(rest**2)))


def predicted(target: float, w: float, amplitude: float, *, integral: bool) -> float:
    """The quasi-static loop's breathing-band error RMS (N)."""
    kp, ki, kd = paper.paper_gains(target)
    k_s = 1.0 / (1.0 / BELT_N_PER_M + 1.0 / TISSUE_N_PER_M[target])
    c = complex(kp, kd * w - (ki / w if integral else 0.0))
    loop = FORCE_PER_AMP * c * k_s / complex(0.0, w * DAMPING_N_S_PER_M)
    return amplitude * k_s / math.sqrt(2) / abs(1.0 + loop)


def main() -> None:
    scale = float(sys.argv[1]) if len(sys.argv) > 1 else 1.0
    paper.PAPER_GAINS = tuple((t, kp, ki * scale, kd) for t, kp, ki, kd in paper.PAPER_GAINS)
    cfg, profile = load("configs/sim.toml", ())
    cfg = replace(cfg, safety=replace(cfg.safety, ft_disagree_n=20.0))
    changes = sys.argv[2].split(",") if len(sys.argv) > 2 else []
    params = replace(with_tissue(cfg.sim.params, "porcine"),
                     **{k: float(v) for k, v in (c.split("=") for c in changes)})
    breathing = Breathing()
    w = breathing.angular_rate
    print(f"ki x {scale}, {changes or 'nominal'}: target: true band / rest, "
          "FT300 band / rest (N RMS); predicted band PID / P only")
    for target in TISSUE_N_PER_M:
        r = run_trial(cfg, profile, Case("breathing", target, "paper", "fused",
                                         paper.PAPER_RATE_HZ, 1, params, role="paper"))
        if len(r.t) < 3:
            print(f"  {target:4} N: no window ({r.exit_reason})")
            continue
        tb, tr = band(r.t, r.true_force - target, w)
        in_window = (r.ft_t >= r.t[0]) & (r.ft_t <= r.t[-1]) & np.isfinite(r.ft_force)
        fb, fr = band(r.ft_t[in_window], r.ft_force[in_window] - target, w)
        pid = predicted(target, w, breathing.amplitude_m, integral=True)
        p_only = predicted(target, w, breathing.amplitude_m, integral=False)
        print(f"  {target:4} N: true {tb:.3f} / {tr:.3f}, FT300 {fb:.3f} / {fr:.3f}; "
              f"predicted {pid:.3f} / {p_only:.3f}  ({r.exit_reason})")


if __name__ == "__main__":
    main()
