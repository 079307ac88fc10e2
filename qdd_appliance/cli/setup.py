"""``qdd config``, ``qdd profiles``, ``qdd plant`` and ``qdd calibrate``: setting up."""

from __future__ import annotations

import functools
import json
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import click

from ..app.exitcodes import EXIT_CONFIG
from ..config.app import AppConfig
from ..errors import ConfigError, QddError
from ..protocol.profiles import available_profiles, load_profile
from .common import EXIT_CODES_HELP, config_options, fail, load, say, stop_on_signals

# --- configuration, profiles, plant ----------------------------------------------------


@click.group()
def config() -> None:
    """Configuration files."""


@config.command("check", epilog=EXIT_CODES_HELP)
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--set", "sets", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Check with this override (repeatable), as `run --set` would apply it.")
def config_check(file: str, sets: tuple[str, ...]) -> None:
    """Check FILE with the QDD_* environment and any --set: report every problem.

    Prints "ok" and exits 0 for a good configuration; otherwise prints each
    problem with the key that holds it and exits 2.
    """
    from ..config.app import check_config

    problems = check_config(file, overrides=sets)
    for p in problems:
        click.echo(f"error: {p}", err=True)
    if problems:
        click.echo(f"{len(problems)} problem{'s' if len(problems) > 1 else ''} in {file}",
                   err=True)
        sys.exit(EXIT_CONFIG)
    click.echo("ok")


@click.group()
def profiles() -> None:
    """Firmware profiles."""


@profiles.command("list")
def profiles_list() -> None:
    """List the firmware profiles found."""
    for name in available_profiles():
        p = load_profile(name)
        click.echo(f"{name:<24} {p.motor_model:<8} {p.family:<7} {p.description}")


@click.group()
def plant() -> None:
    """The virtual plant."""


#: ``qdd plant characterize``'s measurements, by the name ``--only`` takes
CHARACTERIZE_STEPS = ("backdrive", "force-per-amp", "belt-mode", "friction")


@plant.command("characterize")
@config_options
@click.option("--only", "only", multiple=True, type=click.Choice(CHARACTERIZE_STEPS),
              help="Run only this measurement (repeatable; default: all four, in order).")
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def plant_characterize(config_path: str, sets: tuple[str, ...], only: tuple[str, ...],
                       as_json: bool) -> None:
    """Measure backdrive force, static force per amp, belt-mode frequency and sliding
    friction. A measurement that fails is reported with what the others measured."""
    from ..calibration import characterize as ch

    cfg, profile = load(config_path, sets)
    # characterize() step by step, with progress on stderr (the whole takes minutes)
    steps = [(name, label, step) for name, (label, step) in zip(CHARACTERIZE_STEPS, (
        ("backdrive force", ch.backdrive_force), ("static force per amp", ch.force_per_amp),
        ("belt mode", ch.belt_mode), ("friction sweep", ch.friction_sweep)), strict=True)
        if not only or name in only]
    out: dict[str, Any] = {"profile": profile.name}
    failed: QddError | None = None
    for i, (_, label, step) in enumerate(steps, 1):
        started = time.monotonic()
        say(f"plant characterize: {i}/{len(steps)} {label} ...")
        try:
            out.update(step(cfg, profile))
        except QddError as exc:
            failed = exc
            say(f"plant characterize: {i}/{len(steps)} {label}: failed: {exc}")
            break
        say(f"plant characterize: {i}/{len(steps)} {label}: "
            f"{time.monotonic() - started:.1f} s")
    result = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            click.echo(f"{k:<36} {v}")
    if failed is not None:
        fail(failed)


@click.group()
def calibrate() -> None:
    """Measure this device through its motor (at the bench, with the appliance stopped)."""


def _lockstep_option(f: Any) -> Any:
    return click.option("--lockstep", is_flag=True,
                        help="Sim only: the plant in simulated time, as fast as possible "
                             "(the same steps, deterministic).")(f)


@calibrate.command("friction", epilog=EXIT_CODES_HELP)
@config_options
@_lockstep_option
@click.option("--probe-free", is_flag=True,
              help="Confirm that nothing touches the probe (no patient, phantom or hand): "
                   "the sweep moves it along its travel. Required.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def calibrate_friction(config_path: str, sets: tuple[str, ...], lockstep: bool,
                       probe_free: bool, as_json: bool) -> None:
    """Sliding friction and damping from current and encoder: the [model] gear_coulomb_n.

    Constant currents (0.5 to 1.1 A on an AK60-6, the same forces on another motor)
    drive the free probe out and back, level by level, at a few cm/s; a segment
    ends 4 mm before a soft travel limit, and a speed above 80 % of the
    interlock's, a late status, a motor error or Ctrl-C stops it. Every exit is at
    zero current. Stop the appliance first (systemctl stop qdd-appliance). With a
    sim config it runs on an in-process virtual plant.
    """
    from ..calibration.device import friction_from_config

    if not probe_free:
        raise click.UsageError("--probe-free is required: the sweep drives the probe along "
                               "its travel, so nothing may touch it")
    cfg, result = _calibration(functools.partial(
        friction_from_config, progress=lambda line: say(f"friction sweep: {line}")),
        config_path, sets, lockstep)
    if _print_result(result, as_json):
        return
    ratio = result["friction_damping_n_s_per_m"] / result["friction_damping_nominal_n_s_per_m"]
    click.echo(f"\ndamping is {ratio:.0%} of the model's b_m (N/r)^2; the damping headroom "
               "(control.transient_current_a) relies on the model's: set the measured one")
    click.echo(f"in the config:\n[model]\ngear_coulomb_n = {result['gear_coulomb_n']:.2f}"
               f"  # qdd calibrate friction, less rail_coulomb_n = {cfg.model.rail_coulomb_n:g}"
               f"\nmotor_damping_nm_s_per_rad = {result['motor_damping_nm_s_per_rad']:.4f}"
               "  # qdd calibrate friction")


@calibrate.command("force-per-amp", epilog=EXIT_CODES_HELP)
@config_options
@_lockstep_option
@click.option("--probe-blocked", is_flag=True,
              help="Confirm that the probe rests on a rigid stop (a block on the bench, "
                   "never a person) with the FT300 reading it. Required.")
@click.option("--hold", "hold_s", type=click.FloatRange(1.0, 20.0), default=3.0,
              show_default=True, help="Seconds at each step (longer: a noisier FT300 "
                                      "averages out; the last two thirds count).")
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def calibrate_force_per_amp(config_path: str, sets: tuple[str, ...], lockstep: bool,
                            probe_blocked: bool, hold_s: float, as_json: bool) -> None:
    """The static force per amp on a rigid stop, and this motor's K_t: the
    [model] torque_constant_nm_per_a.

    A 0.5 A preload seats the probe, then the current steps up 0.6 to 1.2 A, 3 s
    each (on an AK60-6; the same forces on another motor: about 23 s, at most
    about 12 N), and the FT300's mean force of each step
    gives the slope. An FT300 reading at the force limit, the probe moving more
    than 3 mm beyond the belt's stretch, a silent FT300, a late status, a motor
    error or Ctrl-C stops it; every exit is at zero current. Needs [ft300] enabled;
    stop the appliance first. With a sim config it runs on an in-process plant.
    """
    from ..calibration.device import force_per_amp_from_config

    if not probe_blocked:
        raise click.UsageError("--probe-blocked is required: the probe must rest on a rigid "
                               "stop, with the FT300 reading it")
    _, result = _calibration(functools.partial(force_per_amp_from_config, hold_s=hold_s),
                             config_path, sets, lockstep)
    if _print_result(result, as_json):
        return
    click.echo(f"\nforce per amp is {result['force_per_amp_error_pct']:+.1f} % against the "
               "model's N K_t / r")
    click.echo(f"in the config:\n[model]\ntorque_constant_nm_per_a = "
               f"{result['torque_constant_nm_per_a']:.4f}  # qdd calibrate force-per-amp")


def _calibration(run: Callable[..., dict[str, Any]], config_path: str, sets: Sequence[str],
                 lockstep: bool) -> tuple[AppConfig, dict[str, Any]]:
    """Load, run with Ctrl-C and SIGTERM as its stop, or exit with the error's code.
    ``lockstep``: the sim's plant in simulated time (refused without the sim)."""
    from ..clock import Clock, LockstepClock, MonotonicClock

    cfg, profile = load(config_path, sets)
    if lockstep and not cfg.sim.enabled:
        fail(ConfigError("--lockstep needs the virtual plant (sim.enabled = true)",
                         key="sim.enabled"))
    stop = stop_on_signals()
    where = "an in-process virtual plant" if cfg.sim.enabled else (
        f"{cfg.bus.interface}:{cfg.bus.channel}")
    when = " in simulated time (lockstep)" if lockstep else ""
    say(f"calibrating motor {cfg.motor.motor_id} on {where}{when}; Ctrl-C stops it at zero "
        "current")
    clock: Clock = LockstepClock() if lockstep else MonotonicClock()
    try:
        return cfg, run(cfg, profile, clock=clock, stop=stop.is_set)
    except QddError as exc:
        fail(exc)


def _print_result(result: dict[str, Any], as_json: bool) -> bool:
    """JSON, or one line per key; True when it was JSON (nothing more to say)."""
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return True
    for k, v in result.items():
        click.echo(f"{k:<36} {v}")
    return False


__all__ = ["calibrate", "config", "plant", "profiles"]
