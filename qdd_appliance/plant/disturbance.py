"""Surface motion profiles: how far the tissue surface moves toward the probe (m)."""

from __future__ import annotations

import bisect
import csv
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from ..errors import ConfigError


class Disturbance(Protocol):
    def __call__(self, t: float) -> float:
        """Surface displacement toward the probe at time ``t`` (m)."""
        ...


@dataclass(frozen=True, slots=True)
class NoMotion:
    def __call__(self, t: float) -> float:
        return 0.0


@dataclass(frozen=True, slots=True)
class Breathing:
    """Sinusoidal breathing: paper 9.9 mm amplitude at 14.6 cycles per minute."""

    amplitude_m: float = 0.0099
    cycles_per_min: float = 14.6
    start_s: float = 0.0

    @property
    def angular_rate(self) -> float:
        """rad/s, computed as :meth:`__call__` computes it."""
        return 2 * math.pi * self.cycles_per_min / 60

    def __call__(self, t: float) -> float:
        if t < self.start_s:
            return 0.0
        phase = 2 * math.pi * self.cycles_per_min / 60 * (t - self.start_s)
        return self.amplitude_m * math.sin(phase)


@dataclass(frozen=True, slots=True)
class Sudden:
    """A sudden movement: raised-cosine rise to ``height_m`` and fall back (paper 20 mm,
    0.25 s rise, 0.25 s fall)."""

    height_m: float = 0.020
    rise_s: float = 0.25
    fall_s: float = 0.25
    start_s: float = 2.0
    hold_s: float = 0.0

    def __call__(self, t: float) -> float:
        u = t - self.start_s
        if u <= 0:
            return 0.0
        if u < self.rise_s:
            return self.height_m * 0.5 * (1 - math.cos(math.pi * u / self.rise_s))
        u -= self.rise_s
        if u < self.hold_s:
            return self.height_m
        u -= self.hold_s
        if u < self.fall_s:
            return self.height_m * 0.5 * (1 + math.cos(math.pi * u / self.fall_s))
        return 0.0


class CsvMotion:
    """Surface positions from a CSV file with columns ``t_s,displacement_mm``."""

    def __init__(self, path: Path) -> None:
        ts: list[float] = []
        ds: list[float] = []
        header_seen = False
        try:
            with path.open(newline="") as fh:
                for n, row in enumerate(csv.reader(fh), start=1):
                    if not row or row[0].strip().startswith("#"):
                        continue
                    try:
                        t, d = float(row[0]), float(row[1]) / 1000.0
                    except (ValueError, IndexError):
                        if not ts and not header_seen:
                            header_seen = True
                            continue  # the first non-comment row may be a header
                        raise ConfigError(f"line {n}: expected t_s,displacement_mm",
                                          source=str(path)) from None
                    if not (math.isfinite(t) and math.isfinite(d)):
                        raise ConfigError(f"line {n}: values must be finite", source=str(path))
                    if ts and t <= ts[-1]:
                        raise ConfigError(f"line {n}: time must increase", source=str(path))
                    ts.append(t)
                    ds.append(d)
        except OSError as exc:
            raise ConfigError(f"cannot read motion CSV: {exc}", source=str(path)) from exc
        if len(ts) < 2:
            raise ConfigError("motion CSV needs at least two rows", source=str(path))
        self._t = ts
        self._d = ds

    @property
    def duration_s(self) -> float:
        """The time of the file's last row (s): the motion holds its last value after."""
        return self._t[-1]

    def __call__(self, t: float) -> float:
        ts, ds = self._t, self._d
        if t <= ts[0]:
            return ds[0]
        if t >= ts[-1]:
            return ds[-1]
        i = bisect.bisect_right(ts, t)
        w = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
        return ds[i - 1] + w * (ds[i] - ds[i - 1])


MOTIONS = ("breathing", "sudden", "none", "csv")


def make_disturbance(kind: str, *, csv_path: str = "", start_s: float = 0.0,
                     amplitude_m: float | None = None) -> Disturbance:
    if kind == "breathing":
        return Breathing(start_s=start_s) if amplitude_m is None else Breathing(
            amplitude_m=amplitude_m, start_s=start_s)
    if kind == "sudden":
        return Sudden(start_s=start_s) if amplitude_m is None else Sudden(
            height_m=amplitude_m, start_s=start_s)
    if kind == "none":
        return NoMotion()
    if kind == "csv":
        if not csv_path:
            raise ConfigError("motion 'csv' needs a csv path", key="disturbance.csv")
        return CsvMotion(Path(csv_path))
    raise ConfigError(f"unknown motion {kind!r} (known: {', '.join(MOTIONS)})",
                      key="disturbance.kind")


#: the scan's six waypoints (u, v) on the back, m: a zigzag over an adult kidney's area
SCAN_WAYPOINTS: tuple[tuple[float, float], ...] = (
    (-0.05, -0.03), (0.05, -0.03), (-0.05, 0.0), (0.05, 0.0), (-0.05, 0.03), (0.05, 0.03))


def back_height(u: float, v: float) -> float:
    """The printed back's height along the probe axis (m, toward the probe): curved across
    (R 0.25 m) and along (R 0.6 m) the back, with a rib-like ridge and a hollow (+/- 2 mm)."""
    h = -(u * u / (2 * 0.25) + v * v / (2 * 0.6))
    h += 0.002 * math.exp(-((u - 0.02) ** 2 + (v + 0.01) ** 2) / (2 * 0.015 ** 2))
    h -= 0.0015 * math.exp(-((u + 0.03) ** 2 + (v - 0.02) ** 2) / (2 * 0.02 ** 2))
    return h


@dataclass(frozen=True, slots=True)
class BackScan:
    """The trajectory scan: breathing plus the back's relief under the moving probe.

    The arm moves the probe along the straight chord between waypoints (offset by the
    probe length along the normals, as the paper's path does) at ``speed_m_s``, with no
    force feedback; along the probe axis the tissue then comes toward the probe by the
    surface's height above that chord. The tilt between normals is left out (cos < 0.3 %
    for the few degrees here)."""

    speed_m_s: float = 0.01
    start_s: float = 0.0
    breathing: Breathing = Breathing()

    @property
    def duration_s(self) -> float:
        return sum(math.dist(a, b) for a, b in itertools.pairwise(SCAN_WAYPOINTS)
                   ) / self.speed_m_s

    def relief(self, t: float) -> float:
        s = max(0.0, t - self.start_s) * self.speed_m_s
        for a, b in itertools.pairwise(SCAN_WAYPOINTS):
            seg = math.dist(a, b)
            if s <= seg:
                w = s / seg
                u, v = a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])
                chord = (1 - w) * back_height(*a) + w * back_height(*b)
                return back_height(u, v) - chord
            s -= seg
        return 0.0

    def __call__(self, t: float) -> float:
        return self.breathing(t) + self.relief(t)
