"""Force profile files, and the check of a profile against the safety bounds before
anything moves (issue 17).

TOML (every key named in an error)::

    name = "ramp and sine"
    start_n = 4.0                      # where the profile starts (the contact setpoint)
    [[segment]]
    hold_s = 2.0
    [[segment]]
    ramp_to_n = 8.0                    # linearly, over duration_s
    duration_s = 2.0
    [[segment]]
    step_to_n = 5.0                    # at rate_n_s
    rate_n_s = 10.0
    [[segment]]
    sine_amplitude_n = 1.0             # about the force it starts from
    sine_hz = 0.25
    duration_s = 8.0
    [[segment]]
    breathing_high_n = 7.0             # within width_deg of phase_deg of the cycle
    phase_deg = 180.0
    width_deg = 90.0
    duration_s = 16.0

CSV: a header ``t_s,force_n`` and rows in increasing time, linearly interpolated
(ramps between the points; the first row at t = 0 is the start).

:func:`profile_problems` refuses, naming the reason: a force above the limit less its
margin (``safety.setpoint_max_n``), at or below the contact threshold (the probe would
lose the tissue), or changing faster than the force controller's working setpoint
follows (:data:`~qdd_appliance.control.pid.SETPOINT_RATE_N_S`, 20 N/s: a
profile faster than that would be tracked late, and the force-tracking interlock
could trip on it).
"""

from __future__ import annotations

import csv
import math
from itertools import pairwise
from pathlib import Path
from typing import Any

from ..control.forceprofile import Breathing, ForceProfile, Hold, Ramp, Segment, Sine, Step
from ..control.pid import SETPOINT_RATE_N_S
from ..errors import ConfigError
from .schema import AppConfig
from .tomlread import load_toml

KINDS = {"hold_s": "hold", "ramp_to_n": "ramp", "step_to_n": "step",
         "sine_amplitude_n": "sine", "breathing_high_n": "breathing"}
KEYS = {"hold": {"hold_s"}, "ramp": {"ramp_to_n", "duration_s"},
        "step": {"step_to_n", "rate_n_s"},
        "sine": {"sine_amplitude_n", "sine_hz", "duration_s"},
        "breathing": {"breathing_high_n", "phase_deg", "width_deg", "duration_s"}}
MAX_DURATION_S = 3600.0


def _number(seg: dict[str, Any], key: str, where: str, *, positive: bool = False) -> float:
    v = seg.get(key)
    name = f"{where}.{key}" if where else key
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"must be a finite number, got {v!r}", key=name)
    if positive and v <= 0:
        raise ConfigError(f"must be positive, got {v!r}", key=name)
    return float(v)


def _segment(seg: object, where: str) -> Segment:
    if not isinstance(seg, dict):
        raise ConfigError("must be a table", key=where)
    kinds = [KINDS[k] for k in seg if k in KINDS]
    if len(kinds) != 1:
        raise ConfigError(f"needs exactly one of {', '.join(KINDS)}, got {sorted(seg)}",
                          key=where)
    kind = kinds[0]
    unknown = set(seg) - KEYS[kind]
    if unknown:
        raise ConfigError(f"unknown key for a {kind} segment (it takes "
                          f"{', '.join(sorted(KEYS[kind]))})", key=f"{where}.{sorted(unknown)[0]}")

    def n(key: str, positive: bool = False) -> float:
        return _number(seg, key, where, positive=positive)

    if kind == "hold":
        return Hold(n("hold_s", True))
    if kind == "ramp":
        return Ramp(n("ramp_to_n"), n("duration_s", True))
    if kind == "step":
        return Step(n("step_to_n"), n("rate_n_s", True))
    if kind == "sine":
        return Sine(n("sine_amplitude_n"), n("sine_hz", True), n("duration_s", True))
    width = n("width_deg", True)
    if width >= 360.0:
        raise ConfigError(f"must be below 360, got {width:g}", key=f"{where}.width_deg")
    return Breathing(n("breathing_high_n"), n("phase_deg"), width, n("duration_s", True))


def parse_profile(data: dict[str, Any], *, name: str = "") -> ForceProfile:
    unknown = set(data) - {"name", "start_n", "segment"}
    if unknown:
        raise ConfigError("unknown key (a profile has name, start_n and [[segment]] tables)",
                          key=sorted(unknown)[0])
    start = _number(data, "start_n", "", positive=True)
    segs = data.get("segment", [])
    if not isinstance(segs, list) or not segs:
        raise ConfigError("a profile needs at least one [[segment]]", key="segment")
    label = data.get("name", name)
    return ForceProfile(start, tuple(_segment(s, f"segment[{i}]") for i, s in enumerate(segs)),
                        name=str(label))


def load_profile_file(path: str | Path) -> ForceProfile:
    """A profile from a ``.toml`` or ``.csv`` file (ConfigError naming what is wrong)."""
    p = Path(path)
    if p.suffix.lower() == ".csv":
        return _from_csv(p)
    return parse_profile(load_toml(p), name=p.stem)


def _from_csv(p: Path) -> ForceProfile:
    try:
        rows = list(csv.reader(p.read_text().splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read: {exc}", source=str(p)) from exc
    if not rows or [c.strip() for c in rows[0]] != ["t_s", "force_n"]:
        raise ConfigError("the first line must be the header t_s,force_n", source=str(p))
    points: list[tuple[float, float]] = []
    for k, row in enumerate(rows[1:], start=2):
        try:
            t, f = (float(c) for c in row)
        except ValueError as exc:
            raise ConfigError(f"two numbers expected, got {row!r}", source=f"{p}:{k}") \
                from exc
        if not (math.isfinite(t) and math.isfinite(f)) or (points and t <= points[-1][0]):
            raise ConfigError(f"times must be finite and increasing, got {row!r}",
                              source=f"{p}:{k}")
        points.append((t, f))
    if len(points) < 2 or points[0][0] != 0.0:
        raise ConfigError("at least two rows, the first at t_s = 0", source=str(p))
    segs = tuple(Ramp(f1, t1 - t0) for (t0, _), (t1, f1) in pairwise(points))
    return ForceProfile(points[0][1], segs, name=p.stem)


def profile_problems(profile: ForceProfile, cfg: AppConfig) -> list[str]:
    """Why ``profile`` must not run under ``cfg`` (empty: it may)."""
    s, c = cfg.safety, cfg.control
    out = []
    top = s.setpoint_max_n()
    if profile.peak_n() > top:
        out.append(f"peaks at {profile.peak_n():.2f} N, above {top:g} N (the force limit "
                   f"{s.force_limit_n:g} N less the margin {s.setpoint_margin_n:g} N)")
    if profile.floor_n() <= c.contact_threshold_n:
        out.append(f"falls to {profile.floor_n():.2f} N, at or below the contact threshold "
                   f"({c.contact_threshold_n:g} N): the probe would lose the tissue")
    rate, follow = profile.max_rate_n_s(), SETPOINT_RATE_N_S
    if rate > follow:
        out.append(f"changes at up to {rate:.1f} N/s, faster than the controller's working "
                   f"setpoint follows ({follow:g} N/s)")
    if profile.duration_s > MAX_DURATION_S:
        out.append(f"lasts {profile.duration_s:.0f} s, more than {MAX_DURATION_S:g} s")
    return out


__all__ = ["load_profile_file", "parse_profile", "profile_problems"]
