"""Issue 13's fifth pass: docs/calibscreen.py with drive effects the plant does not have.

Usage (from the repository root, lockstep, deterministic per seed):

    PYTHONPATH=. python docs/calibscreen5.py --seeds 1 --sudden --relax-crosscheck \
        nominal "release_current_a=0.05" "release_current_a=0.1,released_damping=0.0005"

The same options and output as ``docs/calibscreen.py``; a variant may also carry

- ``release_current_a`` (A): VESC-class FOC firmware releases the motor (PWM off, no
  torque) while the commanded current's magnitude is below ``cc_min_current`` (VESC's
  ``mcpwm_foc_set_current``; its defaults are 0.05-0.1 A);
- ``released_damping`` (Nm s/rad): the motor shaft's damping while released (an open
  winding carries no back-EMF current: only the bearings' and the grease's); without it
  the plant's ``motor_damping_nm_s_per_rad`` stays in force while released.

Both act in the reference substep (``Physics.substep``): with either given, every trial
runs the reference path (``fastloop._reference``), bit-identical to the fast loop on the
nominal plant, only slower. Not part of the package: a script the plant-model document
cites (``docs/plant-model.md``, "The fifth pass").
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from qdd_appliance.plant import fastloop, physics

sys.path.insert(0, str(Path(__file__).resolve().parent))
import calibscreen  # docs/ is not a package

DRIVE_KEYS = ("release_current_a", "released_damping")
_drive: dict[str, float] = {}
_substep = physics.Physics.substep
_run_until = fastloop.run_until
_screen_one = calibscreen._one


def _released_substep(self: physics.Physics, h: float, i_ref: float) -> None:
    """The reference substep behind a firmware that releases the motor below a current."""
    threshold = _drive.get("release_current_a", 0.0)
    released = abs(i_ref) < threshold
    nominal = self.p.motor_damping_nm_s_per_rad
    self._b_gear = _drive.get("released_damping", nominal) if released else nominal
    _substep(self, h, 0.0 if released else i_ref)


def _reference_only(ph: physics.Physics, t_end: float, t_event: float, current_ref: Any,
                    sensor: Any = None, heat_c: float = 0.0, firmware: Any = None) -> int:
    if not _drive:
        return _run_until(ph, t_end, t_event, current_ref, sensor, heat_c, firmware)
    s, h = ph.state, ph.p.substep_s
    if s.t + h > t_end + 1e-12:
        return 0
    return fastloop._reference(ph, t_end + 1e-12, t_event, current_ref, sensor, heat_c)


def _split(spec: str) -> tuple[str, dict[str, float]]:
    """The plant part of a variant (for calibscreen) and its drive effects."""
    plant, drive = [], {}
    for item in ([] if spec == "nominal" else spec.split(",")):
        key, value = item.split("=")
        if key.strip() in DRIVE_KEYS:
            drive[key.strip()] = float(value)
        else:
            plant.append(item)
    return (",".join(plant) or "nominal"), drive


def _one5(job: tuple[str, str, float, int, int, str, bool, float]
          ) -> tuple[str, str, float, int, Any]:
    spec, scenario, target, seed, relax, role, matched, start_in = job
    plant, drive = _split(spec)
    _drive.clear()
    _drive.update(drive)
    _, _, _, _, result = _screen_one((plant, scenario, target, seed, relax, role, matched,
                                      start_in))
    return spec, scenario, target, seed, result


physics.Physics.substep = _released_substep  # type: ignore[method-assign]
fastloop.run_until = _reference_only
calibscreen._one = _one5

if __name__ == "__main__":
    calibscreen.main()
