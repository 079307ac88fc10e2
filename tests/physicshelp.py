"""The plant physics tests' shared pieces: parameter overrides, Physics and a recording current.

Sign convention (qdd_appliance.plant.physics): x is the probe position along the rail,
0 = retracted, growing toward the tissue; positive current pushes the probe out;
gravity pulls along +x when the probe points down (probe_angle_deg = 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import astuple

from qdd_appliance.plant.disturbance import Disturbance
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.physics import Physics, PlantState

#: the bare Hunt-Crossley law (k d^n): no relaxing branch, the surface an ideal position
#: source; the QLV tissue and the platform have their own tests (test_plant_effects.py)
BARE_TISSUE = {"tissue_stiffening_per_m": 0.0, "tissue_relax_fraction": 0.0,
               "platform_lead_m": 0.0}


def _physics(disturbance: Disturbance | None = None, /, **overrides: float) -> Physics:
    return Physics(PlantParams(**overrides), disturbance)


class Recorder:
    """A current reference that also records every substep's state."""

    def __init__(self, current: float | Callable[[PlantState], float]) -> None:
        self._current = current
        self.x_max = -math.inf
        self.x_min = math.inf
        self.belt_abs_max = 0.0
        self.contact_max = 0.0
        self.contact_min = math.inf
        self.all_finite = True
        self.steps = 0

    def __call__(self, s: PlantState) -> float:
        self.steps += 1
        self.x_max = max(self.x_max, s.x)
        self.x_min = min(self.x_min, s.x)
        self.belt_abs_max = max(self.belt_abs_max, abs(s.belt_n))
        self.contact_max = max(self.contact_max, s.contact_n)
        self.contact_min = min(self.contact_min, s.contact_n)
        if not all(math.isfinite(v) for v in astuple(s)):
            self.all_finite = False
        return self._current(s) if callable(self._current) else self._current
