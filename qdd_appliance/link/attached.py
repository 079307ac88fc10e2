"""What the link reads and calls on the appliance it serves: structural types, so that
the link never imports the appliance (the appliance satisfies them as it is)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Protocol

from ..clock import Clock
from ..control.centring import CentringRequest
from ..control.forceprofile import ForceProfile
from ..estimation.kalman import Estimate
from ..protocol import MotorStatus
from ..safety.machine import SafetyMachine, Verdict


class SnapshotView(Protocol):
    """The loop's per-tick snapshot, as telemetry reads it."""

    @property
    def t(self) -> float: ...
    @property
    def phase(self) -> str: ...
    @property
    def force_n(self) -> float: ...
    @property
    def measured_force_n(self) -> float: ...
    @property
    def setpoint_n(self) -> float: ...
    @property
    def position_mm(self) -> float: ...
    @property
    def current_a(self) -> float: ...
    @property
    def temperature_c(self) -> float: ...
    @property
    def rate_hz(self) -> float: ...
    @property
    def missed(self) -> int: ...
    @property
    def faults(self) -> int: ...
    @property
    def active_limit(self) -> int: ...


class LoopStatsView(Protocol):
    """The loop scheduler's statistics, as QDD_LOOP_STATS reports them."""

    rate_hz: float
    missed: int
    max_late_s: float


class PlayerView(Protocol):
    """A force profile playing (the appliance's ProfilePlayer), as telemetry reads it."""

    @property
    def profile(self) -> ForceProfile: ...
    @property
    def t0(self) -> float: ...  # loop time it started (NaN: waiting for contact)


class CentringView(Protocol):
    """The travel centring beside the loop (appliance/centring.py): its requests wait in
    ``outbox`` for the link, which drains it on the loop's thread; ``last`` and
    ``active`` are read by the state queryable (a reference and a flag)."""

    outbox: deque[CentringRequest]
    last: CentringRequest | None

    @property
    def active(self) -> bool: ...


class MotorView(Protocol):
    last_status: MotorStatus | None


class AttachedAppliance(Protocol):
    """The appliance as :class:`~.service.LinkService` uses it."""

    link_ok: bool  # the link writes it; the interlocks watch it while energised

    @property
    def clock(self) -> Clock: ...
    @property
    def machine(self) -> SafetyMachine: ...
    @property
    def motor(self) -> MotorView: ...
    @property
    def snapshot(self) -> SnapshotView | None: ...
    @property
    def estimate(self) -> Estimate | None: ...
    @property
    def last_loop_stats(self) -> LoopStatsView | None: ...
    @property
    def compute_ring(self) -> Sequence[float]: ...
    @property
    def force_profile(self) -> PlayerView | None: ...

    @property
    def centring(self) -> CentringView | None: ...

    def parameters(self) -> dict[str, float]: ...
    def submit(self, command: str, value: float = math.nan,
               reply: Callable[[Verdict], None] | None = None) -> None: ...
    def submit_param(self, key: str, value: float,
                     reply: Callable[[Verdict], None] | None = None) -> None: ...
    def submit_profile(self, profile: ForceProfile | None,
                       reply: Callable[[Verdict], None] | None = None) -> None: ...


__all__ = ["AttachedAppliance", "CentringView", "LoopStatsView", "MotorView", "PlayerView",
           "SnapshotView"]
