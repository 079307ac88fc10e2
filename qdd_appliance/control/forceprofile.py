"""Force profiles: the setpoint as a function of time, not only a constant (issue 17).

A :class:`ForceProfile` is a start force and a list of segments played one after the
other; after the last, the last force holds. Pure values: the time is passed in, from
the profile's start.

- :class:`Hold` ``(duration_s)``: the force stays.
- :class:`Ramp` ``(to_n, duration_s)``: linearly to ``to_n``.
- :class:`Step` ``(to_n, rate_n_s)``: to ``to_n`` at the rate given (a step with a rate
  limit: it lasts ``|to_n - from| / rate_n_s``).
- :class:`Sine` ``(amplitude_n, hz, duration_s)``: about the force it starts from.
- :class:`Breathing` ``(high_n, phase_deg, width_deg, duration_s)``: synchronised to the
  breathing cycle: ``high_n`` within ``width_deg`` of ``phase_deg`` of the cycle (0: the
  surface nearest the probe's home end, 180: farthest from it), the force it starts from
  elsewhere,
  with raised-cosine edges. The phase comes from the caller
  (:class:`~qdd_appliance.estimation.breathing.BreathingPhase`); unknown (NaN), the
  segment holds the force it starts from.

:meth:`ForceProfile.peak_n`, :meth:`~ForceProfile.floor_n` and
:meth:`~ForceProfile.max_rate_n_s` are exact (sine: its peak slope, breathing: the
edges' peak slope at the tracker's shortest period), so a profile can be checked
against the safety bounds before anything moves (``config/profilefile.py``).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

#: the shortest breathing period the breathing segment's edges are rated for (s):
#: 30 cycles/min, twice the paper's quiet breathing
FASTEST_BREATH_S = 2.0


class _InPlace:
    """A segment that lasts ``duration_s`` and ends at the force it starts from."""

    __slots__ = ()
    duration_s: float

    def length(self, from_n: float) -> float:
        return self.duration_s

    def end_n(self, from_n: float) -> float:
        return from_n


@dataclass(frozen=True, slots=True)
class Hold(_InPlace):
    duration_s: float

    def at(self, t: float, from_n: float, phase: float) -> float:
        return from_n


@dataclass(frozen=True, slots=True)
class Ramp:
    to_n: float
    duration_s: float

    def length(self, from_n: float) -> float:
        return self.duration_s

    def end_n(self, from_n: float) -> float:
        return self.to_n

    def at(self, t: float, from_n: float, phase: float) -> float:
        if self.duration_s <= 0.0:
            return self.to_n
        return from_n + (self.to_n - from_n) * min(1.0, t / self.duration_s)


@dataclass(frozen=True, slots=True)
class Step:
    to_n: float
    rate_n_s: float

    def length(self, from_n: float) -> float:
        return abs(self.to_n - from_n) / self.rate_n_s

    def end_n(self, from_n: float) -> float:
        return self.to_n

    def at(self, t: float, from_n: float, phase: float) -> float:
        move = self.rate_n_s * t
        return min(self.to_n, from_n + move) if self.to_n >= from_n else max(
            self.to_n, from_n - move)


@dataclass(frozen=True, slots=True)
class Sine:
    amplitude_n: float
    hz: float
    duration_s: float

    def length(self, from_n: float) -> float:
        return self.duration_s

    def end_n(self, from_n: float) -> float:
        return from_n + self.amplitude_n * math.sin(2 * math.pi * self.hz * self.duration_s)

    def at(self, t: float, from_n: float, phase: float) -> float:
        return from_n + self.amplitude_n * math.sin(2 * math.pi * self.hz * t)


@dataclass(frozen=True, slots=True)
class Breathing(_InPlace):
    high_n: float
    phase_deg: float
    width_deg: float
    duration_s: float

    def at(self, t: float, from_n: float, phase: float) -> float:
        if math.isnan(phase):
            return from_n
        d = abs(math.remainder(math.degrees(phase) - self.phase_deg, 360.0))
        half = self.width_deg / 2.0
        if d <= half:
            return self.high_n
        edge = min(half, 180.0 - half)  # the raised-cosine edge's width, degrees
        if edge <= 0.0 or d >= half + edge:
            return from_n
        w = 0.5 * (1.0 + math.cos(math.pi * (d - half) / edge))
        return from_n + (self.high_n - from_n) * w

    def edge_rate_n_s(self, from_n: float) -> float:
        half = self.width_deg / 2.0
        edge = min(half, 180.0 - half)
        if edge <= 0.0:
            return math.inf
        deg_per_s = 360.0 / FASTEST_BREATH_S
        return abs(self.high_n - from_n) * math.pi / 2.0 / (edge / deg_per_s)


Segment = Hold | Ramp | Step | Sine | Breathing


class ForceProfile:
    """A start force and its segments (see the module); :meth:`at` is the setpoint."""

    def __init__(self, start_n: float, segments: tuple[Segment, ...], *, name: str = "") -> None:
        self.start_n = float(start_n)
        self.segments = tuple(segments)
        self.name = name
        plan: list[tuple[float, float, Segment]] = []  # (start t, from force, segment)
        t, f = 0.0, self.start_n
        for seg in self.segments:
            plan.append((t, f, seg))
            t += seg.length(f)
            f = seg.end_n(f)
        self._plan = plan
        self._starts = tuple(p[0] for p in plan)
        self.duration_s = t
        self.end_n = f
        self._i = 0  # the segment the last call was in (calls go forward in time)

    def at(self, t: float, phase: float = math.nan) -> float:
        """The setpoint ``t`` s after the start (``phase``: the breathing phase, rad)."""
        plan = self._plan
        if t >= self.duration_s or not plan:
            return self.end_n
        i = self._i if self._i < len(plan) and plan[self._i][0] <= t else 0
        while i + 1 < len(plan) and plan[i + 1][0] <= t:
            i += 1
        self._i = i
        t0, f0, seg = plan[i]
        return seg.at(t - t0, f0, phase)

    def position(self, t: float) -> tuple[int, float]:
        """(the segment playing ``t`` s after the start, the time into it); from the end
        on, (the number of segments, the time since the end). Safe from another thread
        than :meth:`at`'s (it keeps no state)."""
        if t >= self.duration_s or not self._plan:
            return len(self._plan), max(0.0, t - self.duration_s)
        i = max(0, bisect_right(self._starts, t) - 1)
        return i, t - self._starts[i]

    def samples(self, dt: float = 0.001) -> list[float]:
        n = max(1, math.ceil(self.duration_s / dt))
        return [self.at(k * dt) for k in range(n + 1)]

    def peak_n(self) -> float:
        peak = self.start_n
        for _t, f, seg in self._plan:
            peak = max(peak, f, seg.end_n(f))
            if isinstance(seg, Sine):
                peak = max(peak, f + abs(seg.amplitude_n))
            elif isinstance(seg, Breathing):
                peak = max(peak, seg.high_n)
        return peak

    def floor_n(self) -> float:
        low = self.start_n
        for _t, f, seg in self._plan:
            low = min(low, f, seg.end_n(f))
            if isinstance(seg, Sine):
                low = min(low, f - abs(seg.amplitude_n))
            elif isinstance(seg, Breathing):
                low = min(low, seg.high_n)
        return low

    def max_rate_n_s(self) -> float:
        rate = 0.0
        for _t, f, seg in self._plan:
            if isinstance(seg, Ramp):
                rate = max(rate, abs(seg.to_n - f) / seg.duration_s if seg.duration_s > 0
                           else math.inf if seg.to_n != f else 0.0)
            elif isinstance(seg, Step):
                rate = max(rate, seg.rate_n_s)
            elif isinstance(seg, Sine):
                rate = max(rate, 2 * math.pi * seg.hz * abs(seg.amplitude_n))
            elif isinstance(seg, Breathing):
                rate = max(rate, seg.edge_rate_n_s(f))
        return rate


__all__ = ["FASTEST_BREATH_S", "Breathing", "ForceProfile", "Hold", "Ramp", "Segment",
           "Sine", "Step"]
