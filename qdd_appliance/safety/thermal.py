"""An i2t model of the motor's winding: it derates the current before it trips.

The board's temperature sensor (the status frame's) sits on the driver, not in the
winding, and lags it by tens of seconds: a stalled probe pressing at the transient
limit heats the winding long before the board notices. So, as motor drives do, the
appliance integrates the current's heating above what the motor carries continuously,

    E += (I^2 - I_rated^2) dt,  E >= 0  (A^2 s)

and allows ``E_max = (I_peak^2 - I_rated^2) t_peak``: the profile's peak current for
``safety.i2t_peak_s`` seconds from cold. Past :data:`DERATE_FROM` of ``E_max`` the
current limit falls linearly from the peak current to the rated one, where ``E`` can
no longer grow; if it reaches ``E_max`` anyway (the limit bypassed, a motor that draws
more than it is told), the interlock trips (OVER_TEMP). The AK60-6's profile: 3.8 A
rated, 11.2 A peak (CubeMars' datasheet). Holding 15 N takes about 1.5 A: the model
stays at zero in every scenario of the benches.
"""

from __future__ import annotations

import math

#: the share of the allowance at which the limit starts to fall
DERATE_FROM = 0.7


class I2t:
    def __init__(self, rated_a: float, peak_a: float, peak_s: float) -> None:
        self.rated_a, self.peak_a = rated_a, max(peak_a, rated_a)
        self.allowance = 0.0  # A^2 s
        self.set_peak_s(peak_s)
        self.energy = 0.0  # A^2 s above the rated current's heating
        self._t = math.nan

    def set_peak_s(self, peak_s: float) -> None:
        """How long the winding takes the peak current from cold (a parameter set)."""
        span = self.peak_a ** 2 - self.rated_a ** 2
        self.allowance = max(span * peak_s if math.isfinite(span) else math.inf, 1e-9)

    def reset(self) -> None:
        """Cold (at start). A fault reset keeps the winding's heat."""
        self.energy, self._t = 0.0, math.nan

    def update(self, now: float, current_a: float) -> None:
        """The current measured at ``now`` (held since the last update)."""
        dt = 0.0 if math.isnan(self._t) else max(0.0, now - self._t)
        self._t = now
        if not math.isfinite(current_a):
            return  # the status plausibility interlock judges the reading
        self.energy = max(0.0, self.energy + (current_a * current_a - self.rated_a ** 2) * dt)

    @property
    def fraction(self) -> float:
        """How much of the allowance is used (1: trip)."""
        return self.energy / self.allowance

    def cap_a(self) -> float:
        """The current limit the winding allows now (inf below DERATE_FROM)."""
        f = self.fraction
        if f <= DERATE_FROM:
            return math.inf
        share = min(1.0, (f - DERATE_FROM) / (1.0 - DERATE_FROM))
        return self.peak_a - share * (self.peak_a - self.rated_a)


__all__ = ["DERATE_FROM", "I2t"]
