"""What the appliance does with the running force-per-amp check (estimation/ktcheck.py):
fused only, in the tick's deferred work, once per FT300 sample.

- past ``model.kt_warn_pct`` from the model's K_t for HOLD_S: a warning event, once
  (the contact transient's first fits swing by several percent);
- past ``model.kt_derate_pct``, and only for a motor *stronger* than believed: the
  identified ratio is applied, as :attr:`KtWatch.scale` (the loop divides the current it
  sends by it, and multiplies what the estimator and the twin are told was in force by
  it), moving at ``SCALE_RATE_PER_S`` (rate-limited, no step), never past
  ``model.kt_derate_max_pct``. Its target only rises: a later, lower fit does not undo
  it (that would raise the current for the same believed force).
  A weaker motor is only warned of: applying it would raise the current for the same
  believed force, pressing harder if the check were wrong;
- past ``model.kt_trip_pct`` for HOLD_S: a trip (``FT_DISAGREE``, named): the wrong
  motor, or a broken sensor.

The derate acts at once (the fit's first confident value): a motor 10 % stronger than
believed rings the loop into an interlock within ~0.25 s of contact.

The scale only ever lowers the current sent (it is at least 1, applied after the
interlocks' limits), so no interlock is loosened. A ratio that is not finite is ignored
(the check drops such fits itself and counts them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config.schema import ModelConfig
from ..estimation.ktcheck import KtCheck
from ..safety.checks import Held
from ..safety.faults import Fault, Trip

FIRST_STEP_S = 0.01  # an FT300 period
HOLD_S = 0.5  # a fit outside the warn or the trip band this long: the warning, the trip
SCALE_RATE_PER_S = 3.0  # how fast the applied ratio moves (a 10 % change: 33 ms)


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
        self.target = 1.0  # where the scale is going: only ever up (a stronger motor)
        self.warned = False
        self.derating = False
        self._last_t = math.nan
        self._out, self._far = Held(), Held()  # outside the warn / the trip band

    def judge(self, now: float) -> tuple[str | None, Trip | None]:
        """After a fitted sample: (an event to note, a trip), either may be None."""
        r = self.check.ratio
        if not math.isfinite(r):
            return None, None
        dev, b = r - 1.0, self.bands
        out_long = self._out(abs(dev) > b.warn, now, HOLD_S)
        if self._far(abs(dev) > b.trip, now, HOLD_S):
            return None, Trip(Fault.FT_DISAGREE, f"force per amp {100 * dev:+.1f} % from "
                              f"the model's (past {100 * b.trip:g} % for {HOLD_S:g} s): the "
                              "wrong motor or a broken FT300", r)
        note = None
        if out_long and not self.warned:
            self.warned = True
            note = (f"force per amp {100 * dev:+.1f} % from the model's (past "
                    f"{100 * b.warn:g} % for {HOLD_S:g} s)")
        if dev > b.derate:
            self.target = max(self.target, min(r, 1.0 + b.derate_max))
            if not self.derating:
                self.derating = True
                note = f"force per amp {100 * dev:+.1f} %: derating to {self.target:.3f}"
        if self.derating:
            self._move(now)
        return note, None

    def _move(self, now: float) -> None:
        """The scale toward the target at SCALE_RATE_PER_S (the first step as if one
        FT300 period had passed)."""
        dt = now - self._last_t if math.isfinite(self._last_t) else FIRST_STEP_S
        self._last_t = now
        step = SCALE_RATE_PER_S * max(0.0, dt)
        self.scale = max(1.0, self.scale + max(-step, min(step, self.target - self.scale)))


__all__ = ["HOLD_S", "SCALE_RATE_PER_S", "KtBands", "KtWatch"]
