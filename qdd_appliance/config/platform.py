"""``[platform]``: the tissue platform's motor, its screw, its soft limits and timeout.

Read like every section (each bad key its own problem), then checked against the
platform's profile (the limits must lie inside what its status reports) and against
``[motor]`` when enabled (the two motors must not share a command or status id on the
bus; ``qdd rig run`` checks it too, enabled or not)."""

from __future__ import annotations

from typing import cast, get_args

from ..errors import ConfigError
from ..hardware.platform import (
    Homing,
    PlatformMode,
    PlatformSettings,
    check_reach,
    ids_clash,
)
from ..protocol.profiles import FirmwareProfile, load_profile
from .layered import LayeredTable
from .schema import MotorConfig, PlatformConfig

MODES: tuple[str, ...] = get_args(PlatformMode)
HOMINGS: tuple[str, ...] = get_args(Homing)


def read_platform(t: LayeredTable) -> PlatformConfig:
    d, s = PlatformConfig(), PlatformSettings()
    before = len(t.problems)
    enabled = t.boolean("enabled", d.enabled)
    motor_id = t.integer("id", d.motor_id, min=0, max=255)
    profile = t.string("profile", d.profile)
    values = dict(
        mode=t.string("mode", s.mode, choices=MODES),
        lead_mm_per_rev=t.number("lead_mm_per_rev", s.lead_mm_per_rev, positive=True,
                                 max=1000.0),
        min_mm=t.number("min_mm", s.min_mm, max=0.0),
        max_mm=t.number("max_mm", s.max_mm, min=0.0),
        status_timeout_s=t.number("status_timeout_s", s.status_timeout_s, positive=True,
                                  max=5.0),
        overtravel_mm=t.number("overtravel_mm", s.overtravel_mm, positive=True, max=100.0),
        homing=t.string("homing", s.homing, choices=HOMINGS),
        home_speed_mm_s=t.number("home_speed_mm_s", s.home_speed_mm_s, positive=True,
                                 max=50.0),
        home_stall_current_a=t.number("home_stall_current_a", s.home_stall_current_a,
                                      positive=True, max=10.0),
        home_backoff_mm=t.number("home_backoff_mm", s.home_backoff_mm, positive=True,
                                 max=500.0),
        home_max_travel_mm=t.number("home_max_travel_mm", s.home_max_travel_mm,
                                    positive=True, max=2000.0),
        speed_mm_s=t.number("speed_mm_s", s.speed_mm_s, positive=True, max=2000.0),
        accel_mm_s2=t.number("accel_mm_s2", s.accel_mm_s2, positive=True, max=100000.0),
    )
    t.done()
    if len(t.problems) > before:
        return PlatformConfig(enabled, motor_id, profile, s)
    try:
        settings = PlatformSettings(mode=cast(PlatformMode, values.pop("mode")),
                                    homing=cast(Homing, values.pop("homing")),
                                    **values)  # type: ignore[arg-type]
    except ConfigError as exc:
        t.report(exc.key or "enabled", exc.message)
        return PlatformConfig(enabled, motor_id, profile, s)
    return PlatformConfig(enabled, motor_id, profile, settings)


def check_platform(t: LayeredTable, platform: PlatformConfig, motor: MotorConfig) -> None:
    """The checks that need the profiles: reach within the status range, no id clash."""
    if t.problems.any_of("platform.profile", "platform.id", "platform.lead_mm_per_rev",
                         "platform.min_mm", "platform.max_mm", "motor.profile", "motor.id"):
        return
    try:
        prof = load_profile(platform.profile)
    except ConfigError as exc:
        t.report("profile", exc.message)
        return
    try:
        check_reach(prof, platform.settings)
    except ConfigError as exc:
        t.report(exc.key, exc.message)
    _check_homing(t, platform.settings, prof)
    try:
        other: FirmwareProfile = load_profile(motor.profile)
    except ConfigError:
        return  # [motor]'s own check reports it
    if platform.enabled and ids_clash(prof, platform.motor_id, other, motor.motor_id):
        t.report("id", f"{platform.motor_id} clashes on the bus with the end-effector's motor "
                 f"(motor.id {motor.motor_id}, {motor.profile}): give the platform another id")


def _check_homing(t: LayeredTable, s: PlatformSettings, prof: FirmwareProfile) -> None:
    if s.homing == "here":
        return
    if prof.family != "servo":
        t.report("homing", f"{s.homing}: homing at an end needs servo firmware (speed mode); "
                 f"{prof.name} homes 'here'")
    key, limit = ("min_mm", s.min_mm) if s.homing == "low-end" else ("max_mm", s.max_mm)
    if abs(limit) >= s.home_backoff_mm:
        t.report(key, f"must lie inside platform.home_backoff_mm ({s.home_backoff_mm:g} mm) "
                 f"with homing = {s.homing!r}: the end is that far from home")


__all__ = ["HOMINGS", "MODES", "check_platform", "read_platform"]
