"""What the appliance does with the running force-per-amp check (estimation/ktcheck.py):
fused only, in the tick's deferred work, once per FT300 sample.

- past ``model.kt_warn_pct`` from the model's K_t: a warning event, once;
- past ``model.kt_derate_pct``, and only for a motor *stronger* than believed: the
  identified ratio is applied, as :attr:`KtWatch.scale` (the loop divides the current it
  sends by it, and multiplies what the estimator and the twin are told was in force by
  it), moving at ``SCALE_RATE_PER_S`` (bumpless), never past ``model.kt_derate_max_pct``.
  A weaker motor is only warned of: applying it would raise the current for the same
  believed force, pressing harder if the check were wrong;
- past ``model.kt_trip_pct``: a trip (``FT_DISAGREE``, named): the wrong motor, or a
  broken sensor.

The scale only ever lowers the current sent (it is at least 1, applied after the
interlocks' limits), so no interlock is loosened. A ratio that is not finite is ignored
(the check drops such fits itself and counts them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config.schema import ModelConfig
from ..estimation.ktcheck import KtCheck
from ..safety.faults import Fault, Trip

SCALE_RATE_PER_S = 0.05  # how fast the applied ratio moves (a 10 % change: 2 s)


@dataclass(frozen=True, slots=True)
class KtBands:
    warn: float  # fractions of the model's force per amp
    derate: float
    derate_max: float
    trip: float

    @staticmethod
    def of(m: ModelConfig) -> KtBands:
        return KtBands(m.kt_warn_pct / 100.0, m.kt_derate_pct / 100.0,
                       m.kt_derate_max_pct / 100.0, m.kt_trip_pct / 100.0)


class KtWatch:
    """The bands of the module over one :class:`KtCheck`."""

    def __init__(self, check: KtCheck, bands: KtBands) -> None:
        self.check, self.bands = check, bands
        self.scale = 1.0  # model amps per motor amp (>= 1)
        self.warned = False
        self.derating = False
        self._last_t = math.nan

    def judge(self, now: float) -> tuple[str | None, Trip | None]:
        """After a fitted sample: (an event to note, a trip), either may be None."""
        r = self.check.ratio
        if not math.isfinite(r):
            return None, None
        dev, b = r - 1.0, self.bands
        if abs(dev) > b.trip:
            return None, Trip(Fault.FT_DISAGREE, f"force per amp {100 * dev:+.1f} % from "
                              f"the model's (past {100 * b.trip:g} %): the wrong motor or "
                              "a broken FT300")
        note = None
        if abs(dev) > b.warn and not self.warned:
            self.warned = True
            note = f"force per amp {100 * dev:+.1f} % from the model's (warn band)"
        if dev > b.derate:
            target = min(r, 1.0 + b.derate_max)
            if not self.derating:
                self.derating = True
                note = f"force per amp {100 * dev:+.1f} %: derating to {target:.3f}"
            self._move(now, target)
        return note, None

    def _move(self, now: float, target: float) -> None:
        step = SCALE_RATE_PER_S * (now - self._last_t) if math.isfinite(self._last_t) else 0.0
        self._last_t = now
        gap = target - self.scale
        self.scale = max(1.0, self.scale + max(-step, min(step, gap)))


__all__ = ["SCALE_RATE_PER_S", "KtBands", "KtWatch"]
