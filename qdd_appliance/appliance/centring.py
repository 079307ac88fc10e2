"""The travel centring beside the loop: the pure policy (control/centring.py) stepped at
its own decimated rate after the tick's snapshot, off the control path.

Each request goes to the :attr:`CentringWatch.listeners` (in lockstep, the rig wires the
simulated arm here) and into :attr:`CentringWatch.outbox`, a bounded deque the link's
feed drains on the loop's thread (app/rig.py, link/feed.py). It reads the tick's
position estimate and changes nothing the force loop uses."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from ..control.centring import CentringParams, CentringPolicy, CentringRequest

OUTBOX_CAPACITY = 16  # requests waiting for the link (5 Hz: 3 s of them); full: oldest go


class CentringWatch:
    """Steps the policy every ``rate / update_hz`` ticks; hands each request on."""

    def __init__(self, params: CentringParams, rate_hz: float) -> None:
        self.policy = CentringPolicy(params)
        self.every = max(1, round(rate_hz / params.update_hz))
        self.listeners: list[Callable[[CentringRequest], None]] = []
        self.outbox: deque[CentringRequest] = deque(maxlen=OUTBOX_CAPACITY)
        self.last: CentringRequest | None = None
        self._n = 0

    @property
    def active(self) -> bool:
        """An episode is open: the arm has been asked and the stroke is not centred yet."""
        return self.policy.active

    def set_rate(self, rate_hz: float) -> None:
        self.every = max(1, round(rate_hz / self.policy.p.update_hz))

    def step(self, now: float, position_m: float, in_contact: bool) -> None:
        self._n += 1
        if self._n < self.every:
            return
        self._n = 0
        req = self.policy.step(now, position_m, in_contact)
        if req is None:
            return
        self.last = req
        self.outbox.append(req)
        for listener in self.listeners:
            listener(req)


__all__ = ["CentringWatch"]
