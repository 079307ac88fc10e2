"""Tissue under the probe: an elastic law that stiffens with indentation, a relaxing
(quasi-linear viscoelastic) share of it, and Hunt-Crossley damping.

F = (1 - g) F_e(d) + F_m + lambda F_e(d) d_dot,
F_e = k d^n  or, with a stiffening rate b > 0 (Fung),  F_e = (k0 / b) (exp(b d) - 1),
dF_m/dt = g dF_e/dt - F_m / tau        (Fung's QLV with one relaxation time)

``g`` is the share of the instantaneous stiffness that relaxes away with time
constant ``tau``: a step indentation first meets k n d^(n-1) and settles at
(1 - g) of it. The force is never negative (no adhesion). Two presets: the
paper's porcine abdominal wall and its gellan phantom (docs/plant-model.md).
"""

from __future__ import annotations

import math
from dataclasses import replace

from .params import PlantParams

TISSUE_FIELDS = ("tissue_stiffness", "tissue_exponent", "tissue_stiffening_per_m",
                 "tissue_initial_stiffness_n_per_m", "tissue_damping_s_per_m",
                 "tissue_relax_fraction", "tissue_relax_time_s")
#: ex vivo porcine abdominal wall (skin, fat, muscle): stiffening (n = 1.5), relaxing
PORCINE: dict[str, float] = {"tissue_stiffness": 3500.0, "tissue_exponent": 1.5,
                             "tissue_stiffening_per_m": 0.0,
                             "tissue_initial_stiffness_n_per_m": 0.0,
                             "tissue_damping_s_per_m": 1.0, "tissue_relax_fraction": 0.3,
                             "tissue_relax_time_s": 1.5}
#: 2.5 % high-acyl gellan gum, E ~ 30 kPa (> 25 kPa): homogeneous, nearly linear, elastic
PHANTOM: dict[str, float] = {"tissue_stiffness": 2400.0, "tissue_exponent": 1.1,
                             "tissue_stiffening_per_m": 0.0,
                             "tissue_initial_stiffness_n_per_m": 0.0,
                             "tissue_damping_s_per_m": 0.3, "tissue_relax_fraction": 0.1,
                             "tissue_relax_time_s": 3.0}
TISSUES: dict[str, dict[str, float]] = {"porcine": PORCINE, "phantom": PHANTOM}


def with_tissue(params: PlantParams, tissue: str) -> PlantParams:
    """``params`` with one of the tissue presets in place of its tissue fields."""
    try:
        return replace(params, **TISSUES[tissue])
    except KeyError:
        raise ValueError(f"unknown tissue {tissue!r} (known: {', '.join(TISSUES)})") from None


class Tissue:
    """The tissue's force and its one internal state (the relaxing branch)."""

    def __init__(self, params: PlantParams) -> None:
        self._k = params.tissue_stiffness
        self._n = params.tissue_exponent
        self._b = params.tissue_stiffening_per_m
        self._k0 = params.tissue_initial_stiffness_n_per_m
        self._lam = params.tissue_damping_s_per_m
        self._g = params.tissue_relax_fraction
        self._tau = params.tissue_relax_time_s
        self._h = 0.0
        self._decay = 1.0
        self.relax_n = 0.0  # the relaxing branch's force F_m (N)
        self.elastic_prev_n = 0.0  # F_e at the last step (the relaxing branch's input)

    def elastic(self, depth: float) -> float:
        if depth <= 0.0:
            return 0.0
        if self._b > 0.0:
            return self._k0 / self._b * math.expm1(self._b * depth)
        return float(self._k * depth ** self._n)

    def stiffness(self, depth: float) -> float:
        """The instantaneous small-signal stiffness dF_e/dd (N/m)."""
        if depth <= 0.0:
            return 0.0
        if self._b > 0.0:
            return self._k0 * math.exp(self._b * depth)
        return float(self._k * self._n * depth ** (self._n - 1.0))

    def peek(self, depth: float, depth_rate: float) -> float:
        """The force at this indentation without advancing the relaxing branch."""
        if depth <= 0.0:
            return 0.0
        fe = self.elastic(depth)
        f = (1.0 - self._g) * fe + self.relax_n + self._lam * fe * depth_rate
        return f if f > 0.0 else 0.0

    def decay_for(self, h: float) -> float:
        """The relaxing branch's decay over one step of ``h`` seconds."""
        if h != self._h:  # the substep is fixed: one exp per plant, not per step
            self._h = h
            self._decay = math.exp(-h / self._tau) if self._tau > 0.0 else 0.0
        return self._decay

    def step(self, h: float, depth: float, depth_rate: float) -> float:
        """Advance the relaxing branch by ``h`` seconds at this indentation; the force."""
        self.decay_for(h)
        fe = self.elastic(depth)
        self.relax_n = (self.relax_n + self._g * (fe - self.elastic_prev_n)) * self._decay
        self.elastic_prev_n = fe
        return self.peek(depth, depth_rate)

    def law(self, h: float) -> tuple[float, ...]:
        """The constants of :meth:`step` for a step of ``h`` (the plant's fast loop runs it
        inlined): k, n, b, k0 / b, lambda, g, 1 - g and the relaxing branch's decay."""
        b = self._b
        return (self._k, self._n, b, self._k0 / b if b > 0.0 else 0.0, self._lam, self._g,
                1.0 - self._g, self.decay_for(h))
