"""Firmware profiles: every shipped file loads; every defect names the file and the key."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from qdd_appliance.errors import ConfigError, ProfileError
from qdd_appliance.protocol.profiles import (
    FAMILIES,
    FirmwareProfile,
    available_profiles,
    find_profile,
    load_profile,
)

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "firmware_profiles"
SHIPPED = sorted(SHIPPED_DIR.glob("*.toml"))
SHIPPED_NAMES = [p.stem for p in SHIPPED]


def test_there_are_shipped_profiles() -> None:
    assert len(SHIPPED) >= 6
    assert {"ak60-6-servo", "ak60-6-mit-v1", "ak60-6-mit-v3"} <= set(SHIPPED_NAMES)
    assert set(SHIPPED_NAMES) <= set(available_profiles())


@pytest.mark.parametrize("name", SHIPPED_NAMES)
def test_shipped_profile_loads(name: str) -> None:
    prof = load_profile(name)
    assert isinstance(prof, FirmwareProfile)
    assert prof.name == name  # [profile].name matches the file name
    assert prof.family in FAMILIES
    assert Path(prof.path).name == f"{name}.toml"
    assert prof.motor.gear_ratio > 0
    assert prof.motor.peak_current_a >= prof.motor.rated_current_a
    assert prof.current_limit_a == prof.motor.peak_current_a
    assert 0 <= prof.motor.default_motor_id <= 255
    assert prof.error_codes[0] == "none"
    assert prof.error_name(0) == "none"
    assert "unknown" in prof.error_name(250)
    if prof.family == "servo":
        assert prof.servo is not None
        assert prof.mit is None
        assert prof.ids.extended
    else:
        assert prof.mit is not None
        assert prof.servo is None
        assert prof.ids.extended == (prof.family == "mit-v3")
        assert (prof.mit.p_bits, prof.mit.v_bits, prof.mit.kp_bits, prof.mit.kd_bits,
                prof.mit.t_bits) == (16, 12, 12, 12, 12)


@pytest.mark.parametrize("path", SHIPPED, ids=SHIPPED_NAMES)
def test_profile_loads_by_path(path: Path) -> None:
    by_path = load_profile(str(path))
    by_name = load_profile(path.stem)
    assert by_path.path == str(path)
    assert dataclasses.replace(by_name, path=by_path.path) == by_path
    assert find_profile(str(path)) == path


def test_profile_loads_by_relative_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(SHIPPED_DIR.parent)
    prof = load_profile("firmware_profiles/ak60-6-servo.toml")
    assert prof.name == "ak60-6-servo"


def test_ak60_6_servo_values() -> None:
    prof = load_profile("ak60-6-servo")
    assert prof.family == "servo"
    assert prof.motor.gear_ratio == 6.0
    assert prof.motor.pole_pairs == 14
    assert prof.motor.default_motor_id == 0x68
    assert prof.ids.reply_id(0x68) == 0x2968
    assert prof.servo is not None
    assert prof.servo.position_scale == 10000.0
    assert prof.servo.origin_modes == (0, 1)
    assert prof.motor.output_torque_per_amp == pytest.approx(0.078 * 6)
    # 5040 ERPM = 5040 / (14 * 6) = 60 output rpm = 2 pi rad/s
    assert prof.motor.erpm_to_output_rad_s(5040.0) == pytest.approx(2 * math.pi)
    assert prof.motor.output_rad_s_to_erpm(2 * math.pi) == pytest.approx(5040.0)


def test_unknown_name_lists_known_profiles() -> None:
    with pytest.raises(ProfileError) as info:
        load_profile("ak99-no-such-motor")
    msg = str(info.value)
    assert "ak99-no-such-motor" in msg
    assert "unknown" in msg
    for name in SHIPPED_NAMES:
        assert name in msg
    assert info.value.source == "ak99-no-such-motor"
    assert info.value.code == "profile"
    assert isinstance(info.value, ConfigError)


def test_missing_file_by_path(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(ProfileError) as info:
        load_profile(str(missing))
    assert str(missing) in str(info.value)
    assert "not found" in str(info.value)


def test_profile_dir_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = (SHIPPED_DIR / "ak60-6-servo.toml").read_text()
    (tmp_path / "my-motor.toml").write_text(text.replace('name = "ak60-6-servo"',
                                                         'name = "my-motor"'))
    monkeypatch.setenv("QDD_PROFILE_DIR", str(tmp_path))
    assert "my-motor" in available_profiles()
    prof = load_profile("my-motor")
    assert prof.name == "my-motor"
    assert prof.path == str(tmp_path / "my-motor.toml")


# --- frozen ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED_NAMES)
def test_profile_is_frozen(name: str) -> None:
    prof = load_profile(name)
    with pytest.raises(AttributeError):
        prof.name = "other"  # type: ignore[misc]
    with pytest.raises(AttributeError):
        prof.family = "servo"  # type: ignore[misc]
    with pytest.raises(AttributeError):
        prof.motor.gear_ratio = 1.0  # type: ignore[misc]
    with pytest.raises(AttributeError):
        prof.ids.extended = not prof.ids.extended  # type: ignore[misc]
    with pytest.raises(AttributeError):
        prof.status.current_a_per_lsb = 1.0  # type: ignore[misc]
    with pytest.raises((AttributeError, TypeError)):
        prof.new_attribute = 1  # type: ignore[attr-defined]
    if prof.servo is not None:
        with pytest.raises(AttributeError):
            prof.servo.position_scale = 10.0  # type: ignore[misc]
        assert isinstance(prof.servo.origin_modes, tuple)
    if prof.mit is not None:
        with pytest.raises(AttributeError):
            prof.mit.t_max = 1e9  # type: ignore[misc]


# --- broken copies in tmp_path --------------------------------------------------------------


def _copy(tmp_path: Path, source: str, old: str, new: str, *, name: str = "broken") -> Path:
    text = (SHIPPED_DIR / f"{source}.toml").read_text()
    assert text.count(old) == 1, f"{old!r} not found once in {source}"
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new))
    return path


def _fails(path: Path, key: str) -> ProfileError:
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    err = info.value
    msg = str(err)
    assert str(path) in msg
    assert key in msg
    # "<file>:<dotted.key>: <what is wrong>"
    assert msg.startswith(f"{path}:{key}: ")
    assert err.source == str(path)
    assert err.key == key
    return err


CASES = [
    # (a) a missing required key
    pytest.param("ak60-6-servo", "gear_ratio = 6.0\n", "", "motor.gear_ratio", "missing",
                 id="missing-motor.gear_ratio"),
    pytest.param("ak60-6-servo", 'family = "servo"\n', "", "profile.family", "missing",
                 id="missing-profile.family"),
    pytest.param("ak60-6-servo", "origin_modes = [0, 1]", "", "servo.origin_modes", "missing",
                 id="missing-servo.origin_modes"),
    pytest.param("ak60-6-mit-v1", "\nt_max = 15.0\n", "\n", "mit.t_max", "missing",
                 id="missing-mit.t_max"),
    pytest.param("ak60-6-servo", "[timeout]\ncommand_timeout_ms = 1000", "", "timeout",
                 "missing", id="missing-table-timeout"),
    # (b) an unknown extra key
    pytest.param("ak60-6-servo", "gear_ratio = 6.0\n", 'gear_ratio = 6.0\ncolour = "red"\n',
                 "motor.colour", "unknown", id="unknown-motor.colour"),
    pytest.param("ak60-6-servo", "duty_max = 0.95\n", "duty_max = 0.95\nduty_min = 0.0\n",
                 "servo.duty_min", "unknown", id="unknown-servo.duty_min"),
    pytest.param("ak60-6-servo", "[timeout]", "[extra]\nx = 1\n\n[timeout]", "extra",
                 "unknown", id="unknown-table-extra"),
    # (c) a wrong type
    pytest.param("ak60-6-servo", "gear_ratio = 6.0", 'gear_ratio = "six"', "motor.gear_ratio",
                 "number", id="type-motor.gear_ratio"),
    pytest.param("ak60-6-servo", "pole_pairs = 14", "pole_pairs = 14.5", "motor.pole_pairs",
                 "integer", id="type-motor.pole_pairs"),
    pytest.param("ak60-6-servo", "gear_ratio = 6.0", "gear_ratio = true", "motor.gear_ratio",
                 "number", id="type-bool-as-number"),
    pytest.param("ak60-6-servo", "extended = true", "extended = 1", "ids.extended",
                 "true or false", id="type-ids.extended"),
    pytest.param("ak60-6-servo", "origin_modes = [0, 1]", 'origin_modes = "0,1"',
                 "servo.origin_modes", "list", id="type-servo.origin_modes"),
    pytest.param("ak60-6-servo", 'mode = "query-reply"', 'mode = "sometimes"', "status.mode",
                 "one of", id="choice-status.mode"),
    pytest.param("ak60-6-servo", 'family = "servo"', 'family = "mit-v9"', "profile.family",
                 "one of", id="choice-profile.family"),
    pytest.param("ak60-6-mit-v1", 'temperature = "raw"', "temperature = 40",
                 "mit.temperature", "string", id="type-mit.temperature"),
    pytest.param("ak60-6-servo", "1 = \"over-temperature\"", "1 = 7", "errors.1", "string",
                 id="type-errors.1"),
    # (d) an out-of-range value
    pytest.param("ak60-6-servo", "gear_ratio = 6.0", "gear_ratio = -6.0", "motor.gear_ratio",
                 "> 0", id="range-motor.gear_ratio"),
    pytest.param("ak60-6-servo", "gear_ratio = 6.0", "gear_ratio = nan", "motor.gear_ratio",
                 "finite", id="nan-motor.gear_ratio"),
    pytest.param("ak60-6-servo", "default_motor_id = 104", "default_motor_id = 256",
                 "motor.default_motor_id", "<= 255", id="range-motor.default_motor_id"),
    pytest.param("ak60-6-servo", "peak_current_a = 11.2", "peak_current_a = 1.0",
                 "motor.peak_current_a", "rated", id="range-peak-below-rated"),
    pytest.param("ak60-6-servo", "duty_max = 0.95", "duty_max = 1.5", "servo.duty_max",
                 "<= 1", id="range-servo.duty_max"),
    pytest.param("ak60-6-servo", "periodic_hz = 50.0", "periodic_hz = 0.0",
                 "status.periodic_hz", ">= 1", id="range-status.periodic_hz"),
    pytest.param("ak60-6-servo", "origin_modes = [0, 1]", "origin_modes = [0, 300]",
                 "servo.origin_modes", "0-255", id="range-servo.origin_modes"),
    pytest.param("ak60-6-servo", "position_scale = 10000.0", "position_scale = 1e9",
                 "servo.position_scale", "int32", id="range-int32-overflow"),
    pytest.param("ak60-6-servo", "command_timeout_ms = 1000", "command_timeout_ms = -1",
                 "timeout.command_timeout_ms", ">= 0", id="range-timeout"),
    pytest.param("ak60-6-mit-v1", "p_max = 12.5", "p_max = -20.0", "mit.p_max",
                 "greater than", id="range-mit.p_max"),
    pytest.param("ak60-6-mit-v1", "v_bits = 12", "v_bits = 11", "mit.v_bits", "fixed",
                 id="range-mit-bits"),
    pytest.param("ak60-6-mit-v1", "command_base = 0x000", "command_base = 0x800",
                 "ids.command_base", "<= 2047", id="range-ids.command_base-11bit"),
    pytest.param("ak60-6-servo", '7 = "motor lock-up"', '300 = "motor lock-up"', "errors.300",
                 "0-255", id="range-errors-key"),
    pytest.param("ak60-6-servo", '0 = "none"\n', "", "errors.0", "code 0",
                 id="missing-errors.0"),
    # (f) family / id-width mismatch
    pytest.param("ak60-6-mit-v1", "extended = false", "extended = true", "ids.extended",
                 "standard", id="mit-v1-extended"),
    # servo / mit-v3 on standard ids: their bases (0x2900, 0x0800) do not fit 11 bits
    pytest.param("ak60-6-servo", "extended = true", "extended = false", "ids.reply_base",
                 "<= 2047", id="servo-standard"),
    pytest.param("ak60-6-mit-v3", "extended = true", "extended = false", "ids.command_base",
                 "<= 2047", id="mit-v3-standard"),
]


@pytest.mark.parametrize(("source", "old", "new", "key", "words"), CASES)
def test_broken_profile_names_file_and_key(tmp_path: Path, source: str, old: str, new: str,
                                           key: str, words: str) -> None:
    path = _copy(tmp_path, source, old, new)
    err = _fails(path, key)
    assert words in err.message


@pytest.mark.parametrize("source", ["ak60-6-servo", "ak60-6-mit-v3"])
def test_extended_family_on_standard_ids(tmp_path: Path, source: str) -> None:
    # (f) the other way round, with bases that fit 11 bits: the family rule names ids.extended
    text = (SHIPPED_DIR / f"{source}.toml").read_text()
    text = text.replace("extended = true", "extended = false", 1)
    text = text.replace("command_base = 0x0800", "command_base = 0x000", 1)
    text = text.replace("reply_base = 0x2900", "reply_base = 0x100", 1)
    path = tmp_path / "broken.toml"
    path.write_text(text)
    err = _fails(path, "ids.extended")
    assert "extended" in err.message


def test_wrong_table_type(tmp_path: Path) -> None:
    # the [motor] table replaced by a scalar: motor = 5
    text = (SHIPPED_DIR / "ak60-6-servo.toml").read_text()
    text = text.replace("[profile]", "motor = 5\n\n[profile]", 1).replace("[motor]", "[gone]", 1)
    path = tmp_path / "broken.toml"
    path.write_text(text)
    err = _fails(path, "motor")
    assert "table" in err.message


def test_invalid_toml_names_file(tmp_path: Path) -> None:
    path = _copy(tmp_path, "ak60-6-servo", "gear_ratio = 6.0", "gear_ratio = = 6.0")
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    msg = str(info.value)
    assert str(path) in msg
    assert "TOML" in msg
    assert "line" in msg  # tomllib's position, so the user can find it
    assert info.value.source == str(path)
    assert isinstance(info.value.__cause__, Exception)


def test_invalid_toml_duplicate_key(tmp_path: Path) -> None:
    path = _copy(tmp_path, "ak60-6-servo", "gear_ratio = 6.0", "gear_ratio = 6.0\ngear_ratio = 7")
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    assert str(path) in str(info.value)


def test_binary_garbage_is_a_profile_error(tmp_path: Path) -> None:
    path = tmp_path / "garbage.toml"
    path.write_bytes(b"\xff\xfe\x00\x01 not toml \x80")
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    assert str(path) in str(info.value)


def test_unknown_keys_all_listed(tmp_path: Path) -> None:
    path = _copy(tmp_path, "ak60-6-servo", "gear_ratio = 6.0\n",
                 "gear_ratio = 6.0\nzeta = 1\nalpha = 2\n")
    err = _fails(path, "motor.alpha")  # the first, alphabetically
    assert "zeta" in err.message
