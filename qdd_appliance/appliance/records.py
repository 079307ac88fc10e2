"""What the appliance reads from and shows to the rest of the process: the force source
it polls each tick, and the snapshot it leaves after each tick (the status line, the
telemetry and the recording read it)."""

from __future__ import annotations

from typing import NamedTuple, Protocol

from ..hardware.forcesample import ForceSample
from ..safety.faults import Limit
from ..safety.record import TickRecord


class ForceSource(Protocol):
    def poll(self) -> list[ForceSample]: ...


class NoForceSensor:
    """Sensorless operation: nothing to read."""

    def poll(self) -> list[ForceSample]:
        return []


class Snapshot(NamedTuple):
    """What the loop shows after each tick (a named tuple: cheap to build every tick):
    the tick's :class:`~..safety.record.TickRecord`, as the status line, telemetry and the
    recording read it, with what was sent and the loop's rate."""

    t: float
    phase: str  # the state's name
    force_n: float  # estimated contact force
    measured_force_n: float  # latest FT300 sample
    setpoint_n: float
    position_mm: float
    current_a: float
    temperature_c: float
    rate_hz: float  # achieved
    missed: int
    faults: int = 0
    rate_target_hz: float = 0.0  # the rate the boot chose
    record: TickRecord | None = None  # the tick's record, that all of the above is of
    active_limit: int = 0  # safety.faults.Limit: which limit shaped the command sent

    def line(self) -> str:
        limit = f"  limit={Limit(self.active_limit).name}" if self.active_limit else ""
        return (f"{self.phase:<10} F={self.force_n:6.2f} N (ft {self.measured_force_n:6.2f}, "
                f"set {self.setpoint_n:5.2f})  x={self.position_mm:6.2f} mm  "
                f"I={self.current_a:+6.3f} A  T={self.temperature_c:5.1f} C  "
                f"loop={self.rate_hz:6.1f}/{self.rate_target_hz:g} Hz  missed={self.missed}"
                f"{limit}")


__all__ = ["ForceSource", "NoForceSensor", "Snapshot"]
