"""One tick's estimate, the estimator's output (:mod:`.kalman`): a module of its own, so the
records that carry it (safety/record.py) load neither numpy nor the filter's kernels."""

from __future__ import annotations

from typing import NamedTuple


class Estimate(NamedTuple):
    """One tick's estimate (a named tuple: built every tick, at a third of a frozen
    dataclass's cost)."""

    t: float
    force_n: float  # contact force
    force_var: float
    position_m: float  # probe position (belt position minus belt stretch)
    position_var: float
    velocity_m_s: float
    belt_force_n: float
    measured_force_n: float  # latest raw FT300 sample (nan if none yet)
    measured_force_t: float
    ft_rejected: int
    friction_residual_n: float
    surface_velocity_m_s: float  # smooth, lead-compensated (see motion.py)


__all__ = ["Estimate"]
