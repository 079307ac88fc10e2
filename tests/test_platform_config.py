"""The [platform] section: read like the others, every bad key named, ids checked."""

from __future__ import annotations

from pathlib import Path

import pytest

from qdd_appliance.config.app import check_config, load_config

ROOT = Path(__file__).resolve().parent.parent
SIM = ROOT / "configs/sim.toml"
NO_ENV: dict[str, str] = {}


def _problems(*sets: str) -> list[tuple[str, str]]:
    return [(p.key, str(p)) for p in check_config(SIM, env=NO_ENV, overrides=sets)]


def test_the_sim_config_has_the_platform_disabled_on_its_own_id() -> None:
    cfg = load_config(SIM, env=NO_ENV)
    p = cfg.platform
    assert (p.enabled, p.motor_id, p.profile) == (False, 105, "ak80-9-servo")
    assert p.settings.lead_mm_per_rev == 32.0
    assert (p.settings.min_mm, p.settings.max_mm) == (-15.0, 25.0)
    assert p.settings.status_timeout_s == 0.1


def test_overrides_reach_the_settings() -> None:
    cfg = load_config(SIM, env=NO_ENV, overrides=["platform.max_mm=30",
                                                  "platform.mode=position-velocity"])
    assert cfg.platform.settings.max_mm == 30.0
    assert cfg.platform.settings.mode == "position-velocity"


@pytest.mark.parametrize(("setting", "key"), [
    ("platform.lead_mm_per_rev=0", "platform.lead_mm_per_rev"),
    ("platform.min_mm=2", "platform.min_mm"),
    ("platform.max_mm=-1", "platform.max_mm"),
    ("platform.status_timeout_s=0", "platform.status_timeout_s"),
    ("platform.mode=torque", "platform.mode"),
    ("platform.id=300", "platform.id"),
    ("platform.enabled=maybe", "platform.enabled"),
    ("platform.speed_mm_s=-3", "platform.speed_mm_s"),
    ("platform.overtravel_mm=0", "platform.overtravel_mm"),
    ("platform.homing=middle", "platform.homing"),
    ("platform.home_stall_current_a=0", "platform.home_stall_current_a"),
    ("platform.profile=nope", "platform.profile"),
    ("platform.travel=3", "platform.travel"),
])
def test_a_bad_key_is_named(setting: str, key: str) -> None:
    got = _problems(setting)
    assert [k for k, _ in got] == [key], got


def test_every_bad_key_at_once() -> None:
    got = {k for k, _ in _problems("platform.min_mm=2", "platform.max_mm=-1",
                                   "platform.status_timeout_s=0")}
    assert got == {"platform.min_mm", "platform.max_mm", "platform.status_timeout_s"}


def test_an_id_clashing_with_the_end_effector_is_refused() -> None:
    assert _problems("platform.id=104") == []  # disabled: not on this bus
    (key, text), = _problems("platform.id=104", "platform.enabled=true")
    assert key == "platform.id" and "clashes" in text and "motor.id 104" in text


def test_an_mit_platform_on_standard_ids_does_not_clash_with_the_servo_effector() -> None:
    assert _problems("platform.profile=ak80-9-mit-v1", "platform.id=104",
                     "platform.max_mm=40", "platform.enabled=true") == []


def test_limits_past_the_status_range_are_refused() -> None:
    # MIT V1 reports +/-12.5 rad: 63.7 mm at 32 mm/rev
    (key, text), = _problems("platform.profile=ak80-9-mit-v1", "platform.max_mm=70")
    assert key == "platform.max_mm" and "status reports" in text


def test_homing_at_an_end_is_checked_against_the_limits_and_the_firmware() -> None:
    assert _problems("platform.homing=low-end") == []
    (key, text), = _problems("platform.homing=low-end", "platform.min_mm=-20")
    assert key == "platform.min_mm" and "home_backoff_mm" in text
    (key, text), = _problems("platform.homing=high-end")  # max_mm 25 > the 20 mm backoff
    assert key == "platform.max_mm"
    (key, text), = _problems("platform.homing=low-end", "platform.profile=ak80-9-mit-v1")
    assert key == "platform.homing" and "servo firmware" in text
