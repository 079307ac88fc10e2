"""The two values one tick passes along its pipeline (appliance/tick.py):

    sense -> estimate -> TickRecord -> assess -> Assessment -> decide -> limit -> send
                                                                              -> observe

- :class:`TickRecord`: what the tick sensed and estimated, frozen once the estimate is
  made. The interlocks assess it, the current limit reads it, and the snapshot that the
  status line, the telemetry and the recording read carries it.
- :class:`Assessment`: what the interlocks concluded from it: the first trip, and the
  limits the command must keep this tick (the temperature derate, the winding's cap,
  the stopping bound's governor). :meth:`~.interlocks.Interlocks.limit_current` takes it,
  so the limit cannot be applied without the assessment it depends on.

Both are named tuples: one allocation each, built positionally (the control path is
budgeted for a Pi 4); an assessment with no trip and no limit is one shared constant.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..estimation.estimate import Estimate
from ..protocol import MotorStatus
from .faults import Trip
from .states import State


class TickRecord(NamedTuple):
    """One tick's sensing and estimate (see the module)."""

    t: float
    state: State  # the state the tick sensed in (before this tick's trip or arming)
    status: MotorStatus | None  # the motor's last status (maybe an older one)
    status_age_s: float
    new_status: bool  # a status arrived this tick
    status_surplus: int  # statuses beyond one per command (query-reply mode)
    estimate: Estimate
    estimator_ok: bool
    force_rate_n_s: float  # the estimated force's low-passed rate of change
    ft_pair_min_n: float  # the smaller of the last two FT300 samples
    ft_latest_n: float
    ft_age_s: float  # since the last finite FT300 sample
    ft_ref_n: float  # the stopping bound's start: the force at the last FT300 sample...
    ft_ref_x_m: float  # ...and the probe's place then
    model_force_n: float  # the sensorless twin's contact force (nan: none)
    commanded_a: float  # the current in force when the status was measured
    motor_velocity_m_s: float  # the status frame's speed, at the belt
    encoder_speed_m_s: float  # the encoder's progress over the last ~10 ms
    setpoint_n: float
    missed: int  # the scheduler's missed deadlines so far


class Assessment(NamedTuple):
    """The interlocks' verdict on one tick: the first trip (None: none), and the limits
    the current keeps this tick."""

    trip: Trip | None
    derate: float  # the temperature derate of the current limit (1: none)
    i2t_cap_a: float  # the winding's current cap (inf: none)
    push_cap_a: float  # the stopping bound's governor of outward push (inf: none)


#: the assessment of a quiet tick (no allocation when nothing trips or limits)
CLEAR = Assessment(None, 1.0, math.inf, math.inf)

__all__ = ["CLEAR", "Assessment", "TickRecord"]
