"""Every safety threshold: its safe default, and the bounds no configuration can pass.

The bounds are the hardware's and the patient's, not preferences: a force limit above
:data:`FORCE_LIMIT_CEILING_N` (about the pain threshold over the probe face), travel
limits outside the rail, a temperature trip above the firmware's own derating. The
same :data:`BOUNDS` check configuration files, environment, ``--set``, and (issue 5)
parameter sets from the link, so a remote operator meets the same ceilings.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

from ..config.layered import LayeredTable

#: Hard ceiling on the contact-force limit: about the pain threshold over the probe face.
FORCE_LIMIT_CEILING_N = 20.0
#: The firmware's own FET derating starts here (CubeMars V3.2 parameters).
FIRMWARE_DERATE_C = 85.0

LinkLossPolicy = Literal["hold", "release", "retract"]
LINK_LOSS_POLICIES: tuple[LinkLossPolicy, ...] = ("hold", "release", "retract")


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    # --- force -----------------------------------------------------------------------
    force_limit_n: float = 15.0  # trip above (estimate, or two FT300 samples in a row)
    tissue_stiffness_max_n_per_m: float = 1500.0  # the stiffest tissue the guard assumes
    #   (1.5x the calibrated phantom's ~1000 N/m at 15 N; docs/safety.md)
    force_guard_band_n: float = 2.0  # within this of the limit the bound governs the push
    force_rate_limit_n_s: float = 400.0  # a force rising faster than this: trip
    force_rate_debounce_s: float = 0.005
    setpoint_margin_n: float = 1.0  # a setpoint must stay this far below the limit
    force_tracking_n: float = 3.0  # in contact, |force - setpoint| above this...
    force_tracking_s: float = 1.0  # ...for this long (from 1 s after contact): release
    # --- travel and speed (encoder zero = retracted at power-on, outward positive) ---
    travel_min_m: float = 0.0
    travel_max_m: float = 0.049  # the plant and the paper: 15 N at full breathing reach ~48.7
    end_zone_m: float = 0.002  # within this of a soft limit, outward motion is slowed
    end_zone_speed_m_s: float = 0.005
    velocity_limit_m_s: float = 0.25
    velocity_debounce_s: float = 0.003
    encoder_jump_m: float = 0.005  # larger jumps between two statuses are glitches
    encoder_glitch_limit: int = 3  # this many glitches in a row: trip
    # --- motor ----------------------------------------------------------------------
    temp_derate_c: float = 70.0  # the current limit falls linearly from here...
    temp_trip_c: float = 80.0  # ...to zero here, where it trips
    i2t_peak_s: float = 2.0  # the winding takes the peak current this long from cold
    status_timeout_periods: int = 50  # no status for this many control periods: trip
    frozen_status_s: float = 0.1  # identical status values this long while energised
    bus_error_limit: int = 3  # consecutive failed sends: trip
    # --- sensing and timing ---------------------------------------------------------
    ft_dropout_s: float = 0.16  # fused feedback, no FT300 sample this long: release
    ft_disagree_n: float = 5.0  # current-based model vs FT300 (the friction residual)
    ft_disagree_s: float = 0.05
    deadline_burst: int = 50  # more missed deadlines than this within one second: trip
    # --- actions --------------------------------------------------------------------
    link_loss_policy: LinkLossPolicy = "release"
    release_rate_n_s: float = 10.0  # RELEASING ramps the setpoint down this fast
    release_timeout_s: float = 3.0  # then zero current regardless
    fault_ramp_s: float = 0.2  # a "release" trip ramps the current to zero this fast
    stop_fade_s: float = 0.1  # SIGTERM / Ctrl-C: fade-out, then zero current
    boot_timeout_s: float = 0.5  # the self-test waits this long for the motor
    require_firmware_timeout: bool = True  # refuse a profile whose motor never stops alone
    #: at boot, check that the motor really stops alone: a small current toward home,
    #: then silence for the profile's timeout, then the reply to a zero shows what is left
    verify_firmware_timeout: bool = False

    def status_timeout_s(self, rate_hz: float) -> float:
        return self.status_timeout_periods / rate_hz

    def setpoint_max_n(self) -> float:
        return self.force_limit_n - self.setpoint_margin_n


#: Bounds per key: (min, max); ``None`` for no bound on that side.
BOUNDS: dict[str, tuple[float | None, float | None]] = {
    "force_limit_n": (1.0, FORCE_LIMIT_CEILING_N),
    "tissue_stiffness_max_n_per_m": (100.0, 50000.0),
    "force_guard_band_n": (0.0, 10.0),
    "force_rate_limit_n_s": (10.0, 2000.0),
    "force_rate_debounce_s": (0.0, 0.05),
    "setpoint_margin_n": (0.5, 10.0),
    "force_tracking_n": (1.0, 10.0),
    "force_tracking_s": (0.2, 10.0),
    "travel_min_m": (0.0, None),  # the max side is the rail: geometry.travel_m
    "travel_max_m": (0.001, None),
    "end_zone_m": (0.0, 0.010),
    "end_zone_speed_m_s": (0.001, 0.020),
    "velocity_limit_m_s": (0.01, 0.5),
    "velocity_debounce_s": (0.0, 0.02),
    "encoder_jump_m": (0.0005, 0.02),
    "encoder_glitch_limit": (1, 20),
    "temp_derate_c": (20.0, FIRMWARE_DERATE_C - 5.0),
    "temp_trip_c": (25.0, FIRMWARE_DERATE_C),
    "i2t_peak_s": (0.2, 10.0),
    "status_timeout_periods": (2, 500),
    "frozen_status_s": (0.01, 2.0),
    "bus_error_limit": (1, 20),
    "ft_dropout_s": (0.02, 1.0),
    "ft_disagree_n": (1.0, 20.0),
    "ft_disagree_s": (0.01, 2.0),
    "deadline_burst": (1, 500),
    "release_rate_n_s": (1.0, 100.0),
    "release_timeout_s": (0.1, 10.0),
    "fault_ramp_s": (0.0, 1.0),
    "stop_fade_s": (0.0, 0.5),
    "boot_timeout_s": (0.05, 5.0),
}


#: Which way each threshold loosens its protection: +1 a larger value is looser, -1 a
#: smaller one (the thresholds absent here are actions, not protections).
LOOSER: dict[str, int] = {
    "force_limit_n": +1, "tissue_stiffness_max_n_per_m": -1, "force_guard_band_n": -1,
    "force_rate_limit_n_s": +1, "force_rate_debounce_s": +1, "setpoint_margin_n": -1,
    "force_tracking_n": +1, "force_tracking_s": +1, "travel_min_m": -1, "travel_max_m": +1,
    "end_zone_m": -1, "end_zone_speed_m_s": +1, "velocity_limit_m_s": +1,
    "velocity_debounce_s": +1, "encoder_jump_m": +1, "encoder_glitch_limit": +1,
    "temp_derate_c": +1, "temp_trip_c": +1, "i2t_peak_s": +1, "status_timeout_periods": +1,
    "frozen_status_s": +1, "bus_error_limit": +1, "ft_dropout_s": +1, "ft_disagree_n": +1,
    "ft_disagree_s": +1, "deadline_burst": +1, "release_timeout_s": +1, "fault_ramp_s": +1,
    "stop_fade_s": +1,
}

#: The loosest value a parameter set at run time (over the link) may give a detector: a
#: floor under each protection that no remote operator passes, however the others are
#: set. A person at the device may go further, to :data:`BOUNDS`, in the config file.
#: Each sits at 1.5-4x the default: room to tune a trial, never to switch a check off
#: (the red team's set, issue 15: a dead FT300 reached 18.96 N with these at their bounds).
RUNTIME_LOOSEST: dict[str, float] = {
    "force_limit_n": 15.0,  # the prototype's operating range tops out at 15 N (paper)
    "tissue_stiffness_max_n_per_m": 1000.0,  # the calibrated phantom's stiffness at 15 N
    "force_guard_band_n": 1.0,
    "force_rate_limit_n_s": 800.0,
    "force_rate_debounce_s": 0.02,
    "force_tracking_n": 5.0,
    "force_tracking_s": 3.0,
    "velocity_limit_m_s": 0.35,
    "velocity_debounce_s": 0.01,
    "encoder_jump_m": 0.01,
    "encoder_glitch_limit": 8,
    "i2t_peak_s": 4.0,
    "status_timeout_periods": 100,
    "frozen_status_s": 0.5,
    "bus_error_limit": 10,
    "ft_dropout_s": 0.3,
    "ft_disagree_n": 8.0,
    "ft_disagree_s": 0.2,
    "deadline_burst": 100,
    "release_timeout_s": 5.0,
    "fault_ramp_s": 0.5,
    "stop_fade_s": 0.3,
}


def looser(key: str, value: float, than: float) -> bool:
    """Whether ``value`` of the safety threshold ``key`` protects less than ``than``."""
    way = LOOSER.get(key, 0)
    return (value - than) * way > 0


def runtime_problem(key: str, value: float) -> str:
    """Why a run-time (link) set of ``key`` to ``value`` passes its floor ("" if not)."""
    floor = RUNTIME_LOOSEST.get(key)
    if floor is None or not looser(key, value, floor):
        return ""
    side = "at most" if LOOSER[key] > 0 else "at least"
    return (f"set at run time it must be {side} {floor:g} (the floor under this "
            f"protection; the config file may go further), got {value:g}")


def set_problems(s: SafetyConfig) -> dict[str, str]:
    """The thresholds checked together, for a set at run time: each protection must stay
    meaningful whatever the others are. Keyed by the threshold that would be wrong."""
    out = {}
    if s.ft_disagree_n > s.force_limit_n / 2.0:
        out["ft_disagree_n"] = (f"ft_disagree_n ({s.ft_disagree_n:g} N) must stay below half "
                                f"the force limit ({s.force_limit_n:g} N): a dead FT300 is "
                                "doubted only past it")
    if s.force_guard_band_n >= s.force_limit_n - s.setpoint_margin_n:
        out["force_guard_band_n"] = (f"force_guard_band_n ({s.force_guard_band_n:g} N) must "
                                     "be below the highest setpoint (the limit less the margin)")
    if s.force_rate_limit_n_s * s.force_rate_debounce_s > s.force_limit_n / 4.0:
        out["force_rate_limit_n_s"] = (
            f"force_rate_limit_n_s x force_rate_debounce_s "
            f"({s.force_rate_limit_n_s * s.force_rate_debounce_s:g} N) must stay below a "
            "quarter of the force limit: the rise a trip lets through")
    if s.force_tracking_n >= s.force_limit_n - s.setpoint_margin_n:
        out["force_tracking_n"] = (f"force_tracking_n ({s.force_tracking_n:g} N) must be "
                                   "below the highest setpoint")
    return out


def parse_safety(t: LayeredTable, *, travel_m: float) -> SafetyConfig:
    """The ``[safety]`` table; every value inside :data:`BOUNDS`, travel inside the rail."""
    d = SafetyConfig()
    values: dict[str, object] = {}
    for f in fields(SafetyConfig):
        default = getattr(d, f.name)
        if f.name == "link_loss_policy":
            values[f.name] = t.string(f.name, default, choices=LINK_LOSS_POLICIES)
            continue
        if isinstance(default, bool):
            values[f.name] = t.boolean(f.name, default)
            continue
        lo, hi = BOUNDS[f.name]
        if isinstance(default, int):
            values[f.name] = t.integer(f.name, default, min=None if lo is None else int(lo),
                                       max=None if hi is None else int(hi))
        else:
            values[f.name] = t.number(f.name, default, min=lo, max=hi)
    t.done()
    s = SafetyConfig(**values)  # type: ignore[arg-type]
    p = t.problems
    if s.travel_max_m > travel_m and not p.any_of("safety.travel_max_m"):
        t.report("travel_max_m", f"must be inside the rail: <= geometry.travel_m "
                 f"({travel_m:g} m), got {s.travel_max_m:g}")
    if s.travel_min_m >= s.travel_max_m and not p.any_of("safety.travel_min_m",
                                                         "safety.travel_max_m"):
        t.report("travel_min_m", f"must be below safety.travel_max_m ({s.travel_max_m:g} m)")
    if s.temp_derate_c >= s.temp_trip_c and not p.any_of("safety.temp_derate_c",
                                                         "safety.temp_trip_c"):
        t.report("temp_derate_c", f"must be below safety.temp_trip_c ({s.temp_trip_c:g} C)")
    return s


__all__ = ["BOUNDS", "FIRMWARE_DERATE_C", "FORCE_LIMIT_CEILING_N", "LINK_LOSS_POLICIES",
           "LOOSER", "RUNTIME_LOOSEST", "LinkLossPolicy", "SafetyConfig", "looser",
           "parse_safety", "runtime_problem", "set_problems"]
