"""What can go wrong: one flag per interlock, and what a trip asks the loop to do."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal

#: ``zero``: zero current at once (the QDD is backdrivable: the safe default).
#: ``release``: ramp the current to zero over ``safety.fault_ramp_s`` where the fault
#: leaves the force readable and the motor obedient (a sensor dropout, link loss).
Action = Literal["zero", "release"]


class Fault(enum.IntFlag):
    """Fault flags (bit positions match the MAVLink dialect's QDD_FAULT_FLAGS)."""

    NONE = 0
    FORCE_LIMIT = 1 << 0
    FORCE_RATE = 1 << 1
    TRAVEL = 1 << 2
    VELOCITY = 1 << 3
    OVER_TEMP = 1 << 4
    TEMP_DERATE = 1 << 5  # not a trip: the current limit is being derated
    MOTOR_ERROR = 1 << 6
    STATUS_TIMEOUT = 1 << 7
    STATUS_FROZEN = 1 << 8
    BUS_ERROR = 1 << 9
    ESTIMATOR = 1 << 10
    FT_DISAGREE = 1 << 11
    FT_DROPOUT = 1 << 12
    DEADLINES = 1 << 13
    LINK_LOSS = 1 << 14
    ESTOP = 1 << 15
    SELFTEST = 1 << 16
    SOFTWARE = 1 << 17  # an exception in the loop
    # 1 << 18 is the dialect's QDD_FAULT_CONFIG (a configuration refused at start)
    FORCE_TRACKING = 1 << 19  # in contact, the force far from its setpoint for too long


class Limit(enum.IntEnum):
    """Which limit shaped this tick's current command (moteus's "limit" code): stable
    numbers, documented in docs/safety.md; carried in the snapshot, the status line,
    the recording and the telemetry. The first that bound, in the order checked."""

    NONE = 0  # the controller's command went out as it was
    CURRENT = 1  # control.max_current_a (or its damping headroom) clamped it
    TEMP_DERATE = 2  # the board's temperature derates the current limit
    I2T = 3  # the winding's i2t cap
    PUSH_CAP = 4  # the stopping bound governs outward push near the force limit
    END_ZONE = 5  # near the outer soft limit and moving out: no outward push


@dataclass(frozen=True, slots=True)
class Trip:
    """An interlock's verdict that the appliance must leave service."""

    fault: Fault
    cause: str  # for people: what, how much, against which limit
    value: float = float("nan")  # the offending value (N, m, m/s, C, s ...)
    action: Action = "zero"


def fault_names(flags: int) -> list[str]:
    """The names of the flags set in ``flags`` (``["FORCE_LIMIT", "ESTOP"]``)."""
    return [f.name for f in Fault if f and f.name and flags & f]


__all__ = ["Action", "Fault", "Limit", "Trip", "fault_names"]
