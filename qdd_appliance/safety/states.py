"""The appliance's states, what MAVLink calls them, and the record of each change."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class State(enum.IntEnum):
    """Values match the MAVLink dialect's QDD_STATE (HEARTBEAT custom_mode)."""

    BOOT = 0  # self-test: bus up, motor answers, profile matches, temperature sane
    STANDBY = 1  # zero current; waiting for an operator to arm
    ARMED = 2  # energised, approaching the surface at the approach speed
    IN_CONTACT = 3  # force control active
    RELEASING = 4  # force ramping down (and optionally retracting), then STANDBY
    FAULT = 5  # latched: zero current (or a release ramp to zero) until an explicit reset


#: MAVLink MAV_STATE for each state (HEARTBEAT.system_status).
MAV_STATE = {
    State.BOOT: 1,  # MAV_STATE_BOOT
    State.STANDBY: 3,  # MAV_STATE_STANDBY
    State.ARMED: 4,  # MAV_STATE_ACTIVE
    State.IN_CONTACT: 4,  # MAV_STATE_ACTIVE
    State.RELEASING: 4,  # MAV_STATE_ACTIVE
    State.FAULT: 5,  # MAV_STATE_CRITICAL (6, EMERGENCY, after an emergency stop)
}
MAV_STATE_EMERGENCY = 6

#: States in which the motor may carry current (MAVLink's SAFETY_ARMED flag).
ENERGISED = frozenset({State.ARMED, State.IN_CONTACT, State.RELEASING})


@dataclass(frozen=True, slots=True)
class Event:
    """One state change or fault: when, from what to what, why, and the values."""

    seq: int  # increases by one per event, so a late joiner can see a gap
    t: float  # appliance clock (s)
    from_state: State
    to_state: State
    cause: str
    faults: int = 0  # Fault flags latched after this event
    value: float = math.nan  # the offending or requested value, if any
    force_n: float = math.nan  # estimated contact force at the event
    position_mm: float = math.nan

    def line(self) -> str:
        v = "" if math.isnan(self.value) else f" value={self.value:.4g}"
        f = "" if math.isnan(self.force_n) else f" F={self.force_n:.2f} N"
        return (f"#{self.seq} t={self.t:.3f} {self.from_state.name} -> {self.to_state.name}: "
                f"{self.cause}{v}{f}")


__all__ = ["ENERGISED", "MAV_STATE", "MAV_STATE_EMERGENCY", "Event", "State"]
