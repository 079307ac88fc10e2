"""Configuration: file, environment and --set layered into one frozen, validated object."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from click.testing import CliRunner

from qdd_appliance.cli.main import main
from qdd_appliance.config.app import (
    AppConfig,
    ConfigProblems,
    check_config,
    collect_config,
    load_config,
)
from qdd_appliance.config.layered import Override
from qdd_appliance.errors import ConfigError

from .clirun import qdd

ROOT = Path(__file__).resolve().parent.parent
SIM = ROOT / "configs/sim.toml"
PI = ROOT / "configs/pi.toml"
NO_ENV: dict[str, str] = {}


def _variant(tmp_path: Path, *edits: tuple[str, str], base: Path = SIM) -> Path:
    text = base.read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "variant.toml"
    path.write_text(text)
    return path


def _check(path: Path, *sets: str, env: dict[str, str] | None = None) -> list[str]:
    return [str(p) for p in check_config(path, env=NO_ENV if env is None else env,
                                         overrides=sets)]


# --- the shipped configs ---------------------------------------------------------------


@pytest.mark.parametrize("path", [SIM, PI], ids=["sim", "pi"])
def test_shipped_configs_check_ok(path: Path) -> None:
    r = qdd("config", "check", str(path))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "ok"


def test_pi_config_is_the_device() -> None:
    cfg = load_config(PI, env=NO_ENV)
    assert (cfg.bus.interface, cfg.bus.channel) == ("socketcan", "can0")
    assert cfg.motor.profile == "ak60-6-servo" and cfg.motor.motor_id == 104
    assert not cfg.sim.enabled
    assert cfg.ft300.enabled and cfg.ft300.port == "/dev/ttyUSB0"
    assert (cfg.ft300.axis_sign, cfg.ft300.stall_after_s, cfg.ft300.invalid_after_s) == (
        1, 0.08, 0.16)


def test_sim_config_keeps_its_values() -> None:
    cfg = load_config("configs/sim.toml", env=NO_ENV)
    assert cfg.sim.enabled and cfg.bus.interface == "virtual"
    assert not cfg.ft300.enabled
    assert cfg.control.force_n == 5.0 and cfg.sim.params.surface_m == 0.012  # issue 13: porcine
    assert cfg.control.feedback == "fused"
    assert cfg.overrides == ()


def test_config_is_frozen() -> None:
    cfg = load_config(SIM, env=NO_ENV)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.control.force_n = 9.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.ft300 = cfg.ft300  # type: ignore[misc]


# --- layering --------------------------------------------------------------------------


def test_environment_is_typed_by_the_schema() -> None:
    env = {"QDD_CONTROL_FORCE_N": "7.5", "QDD_MOTOR_ID": "0x69", "QDD_BUS_CHANNEL": "can1",
           "QDD_SIM_SEED": "7", "QDD_FT300_TARE_ON_START": "false",
           "QDD_SIM_PLANT_SURFACE_M": "0.03", "QDD_PROFILE_DIR": "/not/config",
           "HOME": "/elsewhere"}
    cfg = load_config(SIM, env=env)
    assert cfg.control.force_n == 7.5 and isinstance(cfg.control.force_n, float)
    assert cfg.motor.motor_id == 0x69
    assert cfg.bus.channel == "can1"
    assert cfg.sim.seed == 7
    assert cfg.ft300.tare_on_start is False
    assert cfg.sim.params.surface_m == 0.03
    assert "environment QDD_CONTROL_FORCE_N: control.force_n=7.5" in cfg.overrides


def test_set_wins_over_environment_which_wins_over_the_file() -> None:
    env = {"QDD_CONTROL_FORCE_N": "7.5", "QDD_CONTROL_RATE_HZ": "500"}
    cfg = load_config(SIM, env=env, overrides=["control.force_n=8", 'bus.channel="quoted"'])
    assert cfg.control.force_n == 8.0  # --set over env
    assert cfg.control.rate_hz == 500.0  # env over file
    assert cfg.control.max_current_a == 6.0  # the file
    assert cfg.bus.channel == "quoted"
    forced = load_config(SIM, env=env, overrides=[
        "control.force_n=8", Override("control.force_n", "9", "--force")])
    assert forced.control.force_n == 9.0


def test_bad_environment_variable_is_named() -> None:
    problems = _check(SIM, env={"QDD_CONTROL_FORCE_N": "lots"})
    assert problems == ["environment QDD_CONTROL_FORCE_N:control.force_n: "
                        "must be a number, got 'lots'"]
    problems = _check(SIM, env={"QDD_CONTROL_FORCE_NEWTONS": "5"})
    assert problems == ["environment QDD_CONTROL_FORCE_NEWTONS:control.force_newtons: "
                        "unknown key"]
    problems = _check(SIM, env={"QDD_SIM_ENABLED": "maybe"})
    assert problems == ["environment QDD_SIM_ENABLED:sim.enabled: "
                        "must be true or false, got 'maybe'"]


def test_cross_check_names_the_override_that_broke_it() -> None:
    problems = _check(SIM, env={"QDD_CONTROL_FORCE_N": "16"})
    assert problems == ["environment QDD_CONTROL_FORCE_N:control.force_n: "
                        "must be at most safety.force_limit_n less "
                        "safety.setpoint_margin_n (14 N)"]


def test_set_errors_are_named() -> None:
    problems = _check(SIM, "safety.force_limit_n=25", "nonsense", "gadget.size=3",
                      "control=3", "sim.plant=3")
    assert "--set: expected SECTION.KEY=VALUE, got 'nonsense'" in problems
    assert "--set: expected SECTION.KEY=VALUE, got 'control=3'" in problems
    assert "--set:safety.force_limit_n: must be <= 20.0, got 25.0" in problems
    assert "--set:gadget.size: unknown key" in problems
    assert "--set:sim.plant: must be a table, got str" in problems


# --- every problem, each with its key --------------------------------------------------


BROKEN = [
    pytest.param(("force_n = 5.0", "force_n = 5.0\nforce_newtons = 7.0"),
                 "control.force_newtons: unknown key", id="unknown-key"),
    pytest.param(("rate_hz = 1000.0", 'rate_hz = "fast"'),
                 "control.rate_hz: must be a number, got 'fast'", id="wrong-type"),
    pytest.param(("id = 104", "id = 104.5"),
                 "motor.id: must be an integer, got 104.5", id="wrong-type-int"),
    pytest.param(("force_limit_n = 15.0", "force_limit_n = 25.0"),
                 "safety.force_limit_n: must be <= 20.0, got 25.0", id="force-ceiling"),
    pytest.param(("travel_m = 0.052", "travel_m = 0.060"),
                 "geometry.travel_m: must be <= 0.052, got 0.06", id="travel"),
    pytest.param(('interface = "virtual"', 'interface = "udp_multicast"'),
                 "bus.interface: must be one of", id="bad-interface"),
    pytest.param(("axis_sign = 1", "axis_sign = 0"),
                 "ft300.axis_sign: must be +1 or -1, got 0", id="ft300-axis"),
    pytest.param(('profile = "ak60-6-servo"', 'profile = "ak99-1-servo"'),
                 "motor.profile: ak99-1-servo: unknown firmware profile", id="profile"),
    pytest.param(("max_current_a = 6.0", "max_current_a = 12.0"),
                 "control.max_current_a: must not exceed the profile's peak current 11.2 A",
                 id="profile-peak"),
]


@pytest.mark.parametrize(("edit", "expected"), BROKEN)
def test_config_check_names_the_key(tmp_path: Path, edit: tuple[str, str],
                                    expected: str) -> None:
    path = _variant(tmp_path, edit)
    result = CliRunner().invoke(main, ["config", "check", str(path)], env={})
    assert result.exit_code == 2, result.output
    assert f"{path}:{expected}" in result.output
    assert "ok" not in result.stdout.split()


def test_config_check_names_a_bad_environment_variable() -> None:
    result = CliRunner().invoke(main, ["config", "check", str(SIM)],
                                env={"QDD_GEOMETRY_TRAVEL_M": "0.1"})
    assert result.exit_code == 2
    assert ("environment QDD_GEOMETRY_TRAVEL_M:geometry.travel_m: must be <= 0.052, "
            "got 0.1") in result.output


def test_config_check_reports_every_problem_at_once(tmp_path: Path) -> None:
    path = _variant(tmp_path,
                    ("force_n = 5.0", "force_n = 5.0\nforce_newtons = 7.0"),
                    ("rate_hz = 1000.0", 'rate_hz = "fast"'),
                    ("force_limit_n = 15.0", "force_limit_n = 25.0"),
                    ("travel_m = 0.052", "travel_m = 0.060"),
                    ('interface = "virtual"', 'interface = "udp_multicast"'),
                    ("channel = ", "chanel = "))
    env = {"QDD_CONTROL_FORCE_N": "heavy"}
    r = qdd("config", "check", str(path), "--set", "motor.id=300", env=env)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("error: ")]
    keys = ["control.force_newtons", "control.rate_hz", "safety.force_limit_n",
            "geometry.travel_m", "bus.interface", "bus.chanel", "control.force_n",
            "motor.id"]
    for key in keys:
        assert any(f":{key}: " in ln for ln in lines), (key, r.stderr)
    assert len(lines) == len(keys), r.stderr
    assert "environment QDD_CONTROL_FORCE_N:control.force_n" in r.stderr
    assert "--set:motor.id: must be <= 255, got 300" in r.stderr
    assert f"{len(keys)} problems in {path}" in r.stderr


def test_load_config_raises_with_every_problem(tmp_path: Path) -> None:
    path = _variant(tmp_path, ("force_limit_n = 15.0", "force_limit_n = 25.0"),
                    ("travel_m = 0.052", "travel_m = 0.060"))
    with pytest.raises(ConfigProblems) as info:
        load_config(path, env=NO_ENV)
    assert [p.key for p in info.value.problems] == ["geometry.travel_m",
                                                    "safety.force_limit_n"]
    assert "2 configuration problems" in str(info.value)
    assert isinstance(info.value, ConfigError)


def test_a_missing_or_malformed_file_is_one_problem(tmp_path: Path) -> None:
    assert _check(tmp_path / "nope.toml") == [f"{tmp_path / 'nope.toml'}: file not found"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[bus\n")
    (problem,) = _check(bad)
    assert problem.startswith(f"{bad}: not valid TOML")


def test_cross_checks_are_kept() -> None:
    assert _check(SIM, "safety.force_limit_n=5") == [
        f"{SIM}:control.force_n: must be at most safety.force_limit_n less "
        f"safety.setpoint_margin_n (4 N)"]
    assert _check(SIM, "bus.interface=socketcan") == [
        f"{SIM}:sim.enabled: the virtual plant needs bus.interface = 'virtual'"]
    assert _check(SIM, "ft300.enabled=true") == [
        "--set:ft300.enabled: the virtual plant brings its own FT300 model: "
        "set ft300.enabled = false with sim.enabled = true"]
    assert _check(PI, "ft300.invalid_after_s=0.05") == [
        "--set:ft300.invalid_after_s: must be >= ft300.stall_after_s (0.08 s)"]
    assert _check(SIM, "sim.plant.start_position_m=0.06") == [
        "--set:sim.plant.start_position_m: must lie within the travel"]


def test_sensorless_dither_is_checked_against_rate_and_current() -> None:
    (problem,) = _check(SIM, "control.feedback=sensorless", "control.rate_hz=142.8")
    assert "control.sensorless_dither_hz: 100 Hz needs control.rate_hz of at least 400 Hz" \
        in problem
    assert _check(SIM, "control.feedback=sensorless", "control.rate_hz=142.8",
                  "control.sensorless_dither_a=0") == []
    assert _check(SIM, "control.rate_hz=142.8") == []  # fused: no dither, nothing to check
    assert _check(SIM, "control.sensorless_dither_a=3.5") == [
        "--set:control.sensorless_dither_a: 3.5 A is more than half of "
        "control.max_current_a (6 A)"]
    assert _check(SIM, "control.sensorless_dither_a=-1") == [
        "--set:control.sensorless_dither_a: must be >= 0.0, got -1.0"]


def test_a_cross_check_on_a_bad_value_is_not_reported_twice() -> None:
    assert _check(SIM, "control.force_n=x") == [
        "--set:control.force_n: must be a number, got 'x'"]


def test_collect_config_keeps_the_good_sections() -> None:
    cfg, problems = collect_config(SIM, env=NO_ENV, overrides=["control.rate_hz=fast"])
    assert [p.key for p in problems] == ["control.rate_hz"]
    assert isinstance(cfg, AppConfig)
    assert cfg.bus.channel == "qdd-sim" and cfg.motor.motor_id == 104
    assert cfg.control.rate_hz == 1000.0  # the default stands in for the bad value


def test_run_refuses_a_bad_environment_variable() -> None:
    r = qdd("run", "--lockstep", "--duration", "0.1", "-q", env={"QDD_CONTROL_FORCE_N": "-1"})
    assert r.returncode == 2
    assert "environment QDD_CONTROL_FORCE_N:control.force_n: must be >= 0.0" in r.stderr


def test_link_section_parses_and_names_bad_keys() -> None:
    cfg = load_config(SIM, env={"QDD_LINK_CONNECT": "tcp/127.0.0.1:1,tcp/127.0.0.1:2"},
                      overrides=["link.enabled=true", "link.probe_rate_hz=50"])
    assert cfg.link.enabled and cfg.link.session.connect == ("tcp/127.0.0.1:1",
                                                             "tcp/127.0.0.1:2")
    assert cfg.link.service.probe_rate_hz == 50.0
    assert _check(SIM, "link.device=a/b")[0].startswith("--set:link.device: 'a/b' is not")
    assert _check(SIM, "link.probe_rate_hz=5000") == [
        "--set:link.probe_rate_hz: must be a number above 0 and at most 1000, got 5000.0"]
    assert _check(SIM, "link.colour=blue") == ["--set:link.colour: unknown key"]


def test_persisted_parameters_sit_between_file_and_environment(tmp_path: Path) -> None:
    from qdd_appliance.config.app import with_persisted

    store = tmp_path / "params.toml"
    store.write_text("[safety]\nforce_limit_n = 12.5\nvelocity_limit_m_s = 9.0\n"
                     "[control]\nforce_n = 6.0\n")
    said: list[str] = []
    sets = [f"link.params_path={store}"]
    cfg = with_persisted(SIM, env={}, overrides=sets, say=said.append)
    assert cfg.safety.force_limit_n == 12.5 and cfg.control.force_n == 6.0
    # a persisted value past its bound is dropped and reported, the rest kept
    assert cfg.safety.velocity_limit_m_s == 0.25
    assert any("velocity_limit_m_s" in s for s in said)
    # the environment and --set still win over what was persisted
    cfg = with_persisted(SIM, env={"QDD_CONTROL_FORCE_N": "4"},
                         overrides=[*sets, "safety.force_limit_n=14"])
    assert cfg.control.force_n == 4.0 and cfg.safety.force_limit_n == 14.0
