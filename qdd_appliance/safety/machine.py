"""The state machine: which state the appliance is in, and what may move it.

```
BOOT --self-test ok--> STANDBY --arm--> ARMED --contact--> IN_CONTACT
  |                      ^                |                    |
  |                      |                +--release/disarm--> RELEASING --done--> STANDBY
  +--self-test fails--> FAULT <--any trip, emergency stop (from any state)--+
                         |
                         +--reset (only once the cause has cleared)--> STANDBY
```

A trip whose policy is ``release`` (the motor still obeys and the force is still
known: an FT300 dropout, a sensor disagreement) first ramps the current down in
RELEASING with the fault *pending*, then latches FAULT; every other trip latches FAULT
at once. In FAULT and STANDBY the motor is never energised.

FAULT is latched: only :meth:`SafetyMachine.reset` leaves it, and only when the
caller's check of the cause comes back clear. An emergency stop needs nothing else
and is honoured in every state. Every change is an :class:`~.states.Event`, kept in a
bounded history and handed to the listeners (the link, the log).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from .faults import Fault, Trip, fault_names
from .states import ENERGISED, MAV_STATE, MAV_STATE_EMERGENCY, Event, State

HISTORY = 256


@dataclass(frozen=True, slots=True)
class Verdict:
    """What a command got: accepted, or refused with the reason."""

    accepted: bool
    reason: str = ""

    @staticmethod
    def ok(reason: str = "") -> Verdict:
        return Verdict(True, reason)

    @staticmethod
    def no(reason: str) -> Verdict:
        return Verdict(False, reason)


class SafetyMachine:
    def __init__(self, *, history: int = HISTORY) -> None:
        self.state = State.BOOT
        self.faults = Fault.NONE  # latched while in FAULT
        self.fault_cause = ""
        self.pending: Trip | None = None  # a release-policy trip ramping down first
        self.retract = False  # RELEASING also retracts to the inner soft limit
        self.since = 0.0  # time the current state was entered
        self.events: deque[Event] = deque(maxlen=history)
        self.listeners: list[Callable[[Event], None]] = []
        self._seq = 0
        self._context: tuple[float, float] = (math.nan, math.nan)  # force N, position mm

    # --- reading ------------------------------------------------------------------

    @property
    def energised(self) -> bool:
        return self.state in ENERGISED

    @property
    def mav_state(self) -> int:
        if self.state is State.FAULT and self.faults & Fault.ESTOP:
            return MAV_STATE_EMERGENCY
        return MAV_STATE[self.state]

    def context(self, force_n: float, position_mm: float) -> None:
        """The values recorded with the next events (the loop sets them each tick)."""
        self._context = (force_n, position_mm)

    # --- moving -------------------------------------------------------------------

    def _go(self, to: State, t: float, cause: str, value: float = math.nan) -> Event:
        ev = Event(self._seq, t, self.state, to, cause, int(self.faults), value,
                   *self._context)
        self._seq += 1
        if to is not self.state:
            self.state, self.since = to, t
        self.events.append(ev)
        for listener in self.listeners:
            listener(ev)
        return ev

    def note(self, t: float, cause: str, value: float = math.nan) -> Event:
        """An event without a change of state (a refusal, a warning)."""
        return self._go(self.state, t, cause, value)

    def trip(self, trip: Trip, t: float) -> Event:
        """Into FAULT (or, already there, one more latched cause); a ``release`` trip
        from ARMED or IN_CONTACT ramps down in RELEASING first (see the module)."""
        self.faults |= trip.fault
        if (trip.action == "release" and self.pending is None
                and self.state in (State.ARMED, State.IN_CONTACT)):
            self.pending, self.fault_cause = trip, trip.cause
            return self._go(State.RELEASING, t, f"{trip.cause}: ramping down, then FAULT",
                            trip.value)
        if self.state is not State.FAULT:
            self.fault_cause = trip.cause
        self.pending = None
        return self._go(State.FAULT, t, trip.cause, trip.value)

    def latch_pending(self, t: float) -> Event:
        """The release ramp of a pending trip is done: latch FAULT."""
        if self.pending is None:
            raise RuntimeError("latch_pending() without a pending trip")
        trip, self.pending = self.pending, None
        return self._go(State.FAULT, t, f"{trip.cause}: ramped down", trip.value)

    def booted(self, t: float, problem: str | None, detail: str = "") -> Event:
        """Out of BOOT: STANDBY, or FAULT naming ``problem``; ``detail`` (the rate chosen
        for this host) joins the event's cause."""
        if self.state is not State.BOOT:
            raise RuntimeError(f"booted() in {self.state.name}")
        if problem is not None:
            return self.trip(Trip(Fault.SELFTEST, f"self-test failed: {problem}"), t)
        return self._go(State.STANDBY, t, "self-test passed" + (f"; {detail}" if detail else ""))

    def contact(self, t: float, force_n: float) -> Event:
        if self.state is not State.ARMED:
            raise RuntimeError(f"contact() in {self.state.name}")
        return self._go(State.IN_CONTACT, t, "contact", force_n)

    def released(self, t: float, cause: str) -> Event:
        if self.state is not State.RELEASING or self.pending is not None:
            raise RuntimeError(f"released() in {self.state.name}")
        self.retract = False
        return self._go(State.STANDBY, t, cause)

    def begin_release(self, t: float, cause: str, *, retract: bool = False) -> Event | None:
        """ARMED / IN_CONTACT -> RELEASING (None if there is nothing to release)."""
        if self.state not in (State.ARMED, State.IN_CONTACT, State.RELEASING):
            return None
        if self.pending is not None:
            return None  # a fault is ramping down already: nothing else to release
        self.retract = self.retract or retract
        return self._go(State.RELEASING, t, cause)

    # --- operator commands (each returns a Verdict; none raises) -------------------

    def arm(self, t: float, refusal: str | None = None, *,
            cause: str = "armed by operator") -> Verdict:
        """STANDBY -> ARMED; ``refusal`` is the caller's reason it must not (travel...)."""
        if self.state is not State.STANDBY:
            return Verdict.no(f"arm needs STANDBY, appliance is {self.state.name}")
        if refusal:
            return Verdict.no(refusal)
        self._go(State.ARMED, t, cause)
        return Verdict.ok()

    def disarm(self, t: float) -> Verdict:
        if self.state is State.STANDBY:
            return Verdict.ok("already disarmed")
        if self.state is State.ARMED:
            self._go(State.STANDBY, t, "disarmed by operator")
            return Verdict.ok()
        if self.state in (State.IN_CONTACT, State.RELEASING):
            self.begin_release(t, "disarmed by operator: releasing")
            return Verdict.ok("releasing first")
        return Verdict.no(f"disarm not possible in {self.state.name}")

    def release(self, t: float, *, retract: bool = False) -> Verdict:
        what = "retract" if retract else "release"
        if self.state is State.RELEASING:
            if self.pending is None:
                self.retract = self.retract or retract
            return Verdict.ok(f"{what}: already releasing")
        if self.begin_release(t, f"{what} by operator", retract=retract) is None:
            return Verdict.no(f"{what} needs ARMED or IN_CONTACT, appliance is "
                              f"{self.state.name}")
        return Verdict.ok()

    def estop(self, t: float) -> Verdict:
        """Honoured in every state, needs nothing else: zero current at once."""
        self.trip(Trip(Fault.ESTOP, "emergency stop"), t)
        return Verdict.ok()

    def reset(self, t: float, still_wrong: str | None) -> Verdict:
        """FAULT -> STANDBY, only when the caller's check of the cause is clear."""
        if self.state is not State.FAULT:
            return Verdict.no(f"reset needs FAULT, appliance is {self.state.name}")
        if still_wrong:
            return Verdict.no(f"cause not cleared: {still_wrong}")
        cleared = ", ".join(fault_names(self.faults)) or "nothing"
        self.faults, self.fault_cause = Fault.NONE, ""
        self._go(State.STANDBY, t, f"fault reset by operator (cleared {cleared})")
        return Verdict.ok()


__all__ = ["HISTORY", "SafetyMachine", "Verdict"]
