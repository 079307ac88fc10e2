"""Travel centring: when the probe's stroke drifts toward an end of its travel, ask the
arm to move the end-effector so that the probe works about mid-travel again.

A pure policy (:class:`CentringPolicy`): it takes the probe's position estimate and the
time, and returns a :class:`CentringRequest` when one is due. It never touches the force
loop and is not a safety function: the soft travel trip stays the interlocks' own.

- The stroke's centre is a first-order mean of the position (``tau_s``, 2 s: half a
  breathing cycle), so the arm is asked to centre the stroke, not to chase the breathing.
- Hysteresis: a request starts when the probe comes within ``band_m`` of an end of
  ``[0, travel_m]`` while the mean is more than ``clear_m`` off the centre (a stroke
  that is centred but wide is nothing an arm can help), and clears once the mean is
  within ``clear_m`` of it and the probe is clear of the band; one final request with
  urgency 0 says so.
- ``distance_m`` is signed along the probe axis: > 0 asks the arm to move the
  end-effector toward the tissue by that much (the probe is extended: it retracts as
  the arm comes closer), < 0 away from it.
- Urgency: 1 advisory; 2 when the probe is within ``urgent_m`` of an end.
- Only in contact, ``settle_s`` after it began (the contact's transient is not the
  stroke); out of it (the probe retracted in STANDBY, say) an episode clears.
- The distance is from where the arm is now: the mean's offset from the centre less the
  arm's motion the mean has not seen yet. The policy keeps the arm it expects (a ramp
  at ``arm_speed_m_s`` to what it asked) and that ramp through the mean's own filter,
  so the arm is never asked twice for the same millimetres while the mean catches up.
- Publications (each its own ``seq``) at ``rate_hz`` while active, an urgency change at
  once; the policy is stepped at ``update_hz``, decimated from the tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

URGENCY_NONE = 0
URGENCY_ADVISORY = 1
URGENCY_URGENT = 2


@dataclass(frozen=True, slots=True)
class CentringParams:
    """The ``[centring]`` section (config/sections.py validates it)."""

    enabled: bool = False
    travel_m: float = 0.049  # the stroke to keep the probe within (the soft travel's default)
    centre_m: float = math.nan  # where to keep the stroke's mean; NaN: travel_m / 2
    band_m: float = 0.012  # a request starts this close to an end
    clear_m: float = 0.004  # and clears once the mean is this close to the centre
    urgent_m: float = 0.004  # urgency 2 this close to an end
    tau_s: float = 2.0  # the mean's time constant (breathing's ripple in it: a third)
    arm_speed_m_s: float = 0.005  # the arm's expected re-centring speed
    settle_s: float = 0.5  # after contact, the mean settles this long before any request
    rate_hz: float = 5.0  # publications while active
    update_hz: float = 50.0  # how often the policy is stepped

    @property
    def centre(self) -> float:
        return self.travel_m / 2.0 if math.isnan(self.centre_m) else self.centre_m


@dataclass(frozen=True, slots=True)
class CentringRequest:
    """One publication: what the arm should do, and what it was computed from."""

    t: float  # appliance time (s)
    seq: int  # 1 for the first request since start, then +1 per publication
    distance_m: float  # signed: > 0 move the end-effector toward the tissue
    urgency: int  # URGENCY_*; 0: cleared (the last message of an episode)
    position_m: float  # the probe's position estimate
    travel_m: float


class CentringPolicy:
    """Hysteresis, urgency, the arm's expected motion and the rate limit over the probe's
    position (pure: time in)."""

    def __init__(self, params: CentringParams) -> None:
        self.p = params
        self.active = False
        self.mean_m = math.nan
        self.seq = 0
        #: the arm as the policy expects it (a ramp at arm_speed_m_s to what was asked),
        #: that motion as the mean has seen it so far, and where it was asked to go
        self.arm_m = self.arm_seen_m = self.arm_target_m = 0.0
        self._t_prev = math.nan
        self._since = math.nan  # when the contact began
        self._last_pub = -math.inf
        self._last_urgency = URGENCY_NONE

    def step(self, t: float, position_m: float, engaged: bool = True) -> CentringRequest | None:
        """Take the position at ``t``; the request to publish now, if one is due.
        ``engaged``: the probe holds a contact force (IN_CONTACT); otherwise its place
        says nothing about the arm's (retracted in STANDBY), so an episode clears and the
        mean starts afresh at the next contact."""
        p = self.p
        if not engaged or not math.isfinite(position_m):
            self.mean_m = math.nan
            return self._publish(t, 0.0, URGENCY_NONE, position_m) if self.active else None
        remaining = self._track(t, position_m)
        margin = min(position_m, p.travel_m - position_m)  # to the nearer end
        if not self.active:  # near an end, with something for the arm to do
            if margin > p.band_m or t - self._since < p.settle_s or abs(remaining) < p.clear_m:
                return None
            self.active = True
        elif abs(remaining) < p.clear_m and margin > p.band_m:
            return self._publish(t, 0.0, URGENCY_NONE, position_m)
        urgency = URGENCY_URGENT if margin <= p.urgent_m else URGENCY_ADVISORY
        if urgency == self._last_urgency and t - self._last_pub < 1.0 / p.rate_hz - 1e-9:
            return None
        # the mean lags a probe that has just come this way: never ask the arm to move
        # the probe further toward the end it is near (0: the mean is centred already)
        distance = remaining if remaining * (position_m - p.centre) > 0.0 else 0.0
        return self._publish(t, distance, urgency, position_m)

    def _track(self, t: float, position_m: float) -> float:
        """The mean and the expected arm one step on; the distance still to go from where
        the arm is: the mean's offset from the centre less the arm's motion it has not
        seen yet (so the arm is not asked twice for the same millimetres)."""
        p = self.p
        if math.isnan(self.mean_m):
            self.mean_m, self._since, self._t_prev = position_m, t, t
            self.arm_seen_m = self.arm_target_m = self.arm_m  # the arm holds, all seen
            return self.mean_m - p.centre
        dt = max(0.0, t - self._t_prev)
        self._t_prev = t
        a = 1.0 - math.exp(-dt / p.tau_s)
        self.mean_m += (position_m - self.mean_m) * a
        step = p.arm_speed_m_s * dt
        self.arm_m += max(-step, min(step, self.arm_target_m - self.arm_m))
        self.arm_seen_m += (self.arm_m - self.arm_seen_m) * a
        return self.mean_m - p.centre - (self.arm_m - self.arm_seen_m)

    def _publish(self, t: float, distance: float, urgency: int,
                 position_m: float) -> CentringRequest:
        self.seq += 1
        self._last_pub, self._last_urgency = t, urgency
        self.arm_target_m = self.arm_m + distance  # urgency 0: hold where it is
        self.active = urgency != URGENCY_NONE
        return CentringRequest(t, self.seq, distance, urgency, position_m, self.p.travel_m)


def parse_problems(p: CentringParams) -> list[tuple[str, str]]:
    """The cross-checks of a ``[centring]`` section: (key, what is wrong)."""
    out: list[tuple[str, str]] = []
    c = p.centre
    if not 0.0 < c < p.travel_m:
        out.append(("centre_m", f"must lie inside the travel (0, {p.travel_m:g}) m"))
    if p.band_m * 2.0 >= p.travel_m:
        out.append(("band_m", f"must be less than half of travel_m ({p.travel_m:g} m)"))
    if p.urgent_m > p.band_m:
        out.append(("urgent_m", f"must not exceed band_m ({p.band_m:g} m)"))
    if p.clear_m >= p.travel_m / 2.0 - p.band_m:
        out.append(("clear_m", "must be less than the distance from the centre to the band"))
    if p.rate_hz > p.update_hz:
        out.append(("rate_hz", f"must not exceed update_hz ({p.update_hz:g} Hz)"))
    return out


__all__ = ["URGENCY_ADVISORY", "URGENCY_NONE", "URGENCY_URGENT", "CentringParams",
           "CentringPolicy", "CentringRequest", "parse_problems"]
