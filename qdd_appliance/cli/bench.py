"""``qdd bench ...``: benchmarks that print numbers (never used as tests)."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

import click

from ..app.exitcodes import EXIT_TRIPPED
from ..config.app import AppConfig
from ..plant.tissue import TISSUES
from ..protocol.profiles import FirmwareProfile
from .common import DEFAULT_CONFIG, load, parse_targets, stop_on_signals

#: the force bench's scenarios (bench.force.SCENARIOS: kept here so that --help loads no
#: bench; tests/test_bench.py checks that the two agree)
SCENARIO_NAMES = ("breathing", "sudden", "static", "scan")
TISSUE_CHOICES = tuple(TISSUES)


def _load(config_path: str) -> tuple[AppConfig, FirmwareProfile]:
    """The CLI's one loader (layered config, every problem named, exit 2)."""

    return load(config_path, ())


def _config_option(f: Any) -> Any:
    return click.option("--config", "-c", "config_path", default=DEFAULT_CONFIG,
                        show_default=True, type=click.Path(dir_okay=False),
                        help="Appliance configuration (TOML); the benches run on its plant.")(f)


@click.group()
def bench() -> None:
    """Benchmarks: the paper's protocol on the plant, and the real-time loop."""


@bench.command("force")
@_config_option
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False),
              help="Write PNG force-tracking plots here.")
@click.option("--scenario", type=click.Choice([*SCENARIO_NAMES, "all"]),
              help="Run one scenario, or all (default: breathing and sudden).")
@click.option("--tissue", type=click.Choice([*TISSUE_CHOICES, "all"]), default="porcine",
              show_default=True, help="The tissue on the platform.")
@click.option("--motion", type=click.Choice(["breathing", "sudden", "none"]), hidden=True,
              help="Old spelling of --scenario (none = static).")
@click.option("--trials", type=click.IntRange(1, 20), default=3, show_default=True,
              help="Trials per case (seeds 1..N), as the paper's n = 3.")
@click.option("--perturb", is_flag=True,
              help="Rerun the default controller on plants that differ from nominal.")
@click.option("--targets", type=str, default="2.5,5,10,15", show_default=True,
              help="Breathing and static targets (N, comma-separated; the paper's four).")
@click.option("--profile", "profile_file", type=click.Path(dir_okay=False, exists=True),
              help="Track this force profile (TOML or CSV, configs/profiles/) instead: "
                   "static, or breathing with --scenario breathing or a breathing segment.")
@click.option("--centring", is_flag=True,
              help="Instead: the scan (1, 2 cm/s) and soft tissue at 15 N, travel centring "
                   "off and on, with end-stop contact ([centring] tunes it).")
def bench_force(config_path: str, as_json: bool, plot_dir: str | None, scenario: str | None,
                tissue: str, motion: str | None, trials: int, perturb: bool, targets: str,
                profile_file: str | None, centring: bool) -> None:
    """The paper's protocol in lockstep: the paper's PID @142.8 Hz, the arm-only baselines,
    and the appliance's default, fused and sensorless."""
    from ..bench.force import count_trials, plot, run_bench, table
    from ..bench.trial import TrialResult

    if centring:
        _centring_bench(config_path, trials, as_json)
        return
    if profile_file is not None:
        _profile_bench(config_path, profile_file, as_json,
                       None if scenario is None else scenario == "breathing")
        return
    if scenario is None and motion is not None:
        scenario = "static" if motion == "none" else motion
    cfg, profile = _load(config_path)
    if scenario == "all":
        scenarios = list(SCENARIO_NAMES)
    elif scenario:
        scenarios = [scenario]
    else:
        scenarios = ["breathing"] if perturb else ["breathing", "sudden"]
    tissues = list(TISSUE_CHOICES) if tissue == "all" else [tissue]
    levels = parse_targets(targets)
    runs = [(s, t) for t in tissues for s in scenarios]
    total = sum(count_trials(cfg, scenario=s, trials=trials, perturb=perturb, tissue=t,
                             targets=levels) for s, t in runs)
    rows = []
    kept: list[TrialResult] = []
    with click.progressbar(length=total, label="trials", file=sys.stderr) as bar:
        for s, t in runs:
            rows += run_bench(cfg, profile, scenario=s, tissue=t, trials=trials,
                              perturb=perturb, progress=bar.update,
                              keep=kept if plot_dir else None, targets=levels)
    if plot_dir:
        for path in plot(kept, plot_dir):
            click.echo(f"wrote {path}", err=True)
    _echo(as_json, trials, "cases", [r.as_json() for r in rows], lambda: table(rows))


def _echo(as_json: bool, trials: int, key: str, rows: list[dict[str, Any]],
          text: Callable[[], str]) -> None:
    """A bench's rows: one JSON object (the command, the trials, ``key``: the rows), or
    its table."""
    if as_json:
        click.echo(json.dumps({"command": "qdd bench force " + " ".join(sys.argv[3:]),
                               "trials": trials, key: rows}, indent=1))
    else:
        click.echo(text())


def _centring_bench(config_path: str, trials: int, as_json: bool) -> None:
    from ..bench.centring import centring_table, count_centring, run_centring

    cfg, profile = _load(config_path)
    with click.progressbar(length=count_centring(trials), label="trials",
                           file=sys.stderr) as bar:
        rows = run_centring(cfg, profile, trials=trials, progress=bar.update)
    _echo(as_json, trials, "centring", [r.as_json() for r in rows],
          lambda: centring_table(rows))


def _profile_bench(config_path: str, path: str, as_json: bool,
                   breathing: bool | None) -> None:
    """``bench force --profile``: refused profiles exit 2 with every reason."""
    from ..bench.profilebench import run_profile
    from ..config.profilefile import load_profile_file
    from ..errors import ConfigError

    cfg, firmware = _load(config_path)
    try:
        force_profile = load_profile_file(path)
        result = run_profile(cfg, firmware, force_profile, breathing=breathing)
    except (ConfigError, ValueError) as exc:
        click.echo(f"error: profile {path} refused: {exc}", err=True)
        sys.exit(2)
    if as_json:
        click.echo(json.dumps({"command": "qdd bench force " + " ".join(sys.argv[3:]),
                               "profile": result.as_json()}, indent=1))
    else:
        r = result
        click.echo(f"profile {r.name} ({r.scenario}, {r.duration_s:.1f} s): tracking RMSE "
                   f"{r.rmse_n:.3f} N, max |error| {r.max_abs_err_n:.2f} N, mean error "
                   f"{r.mean_err_n:+.3f} N, force {r.min_n:.2f}-{r.max_n:.2f} N ({r.exit})")


@bench.command("loop")
@_config_option
@click.option("--set", "sets", multiple=True, metavar="SECTION.KEY=VALUE",
              help="Override one config value (repeatable), as for qdd run.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
@click.option("--seconds", help="How long the loop runs.", show_default=True,
              type=click.FloatRange(1.0, 600.0), default=30.0)
@click.option("--rt", is_flag=True,
              help="SCHED_FIFO for the control loop only (root or CAP_SYS_NICE).")
@click.option("--plant", "plant_mode", type=click.Choice(["process", "thread"]),
              default="process", show_default=True,
              help="Where the virtual plant runs: a child process on an inter-process CAN "
                   "bus, or a thread of this process on python-can's virtual bus.")
@click.option("--pin/--no-pin", default=True, show_default=True,
              help="With --plant process: the loop on the last CPU, the plant on the others.")
@click.option("--plant-rt/--no-plant-rt", default=None,
              help="With --plant process: SCHED_FIFO for the plant too, below the loop "
                   "(a plant that is never starved, like a motor). Default: with --rt.")
def bench_loop(config_path: str, sets: tuple[str, ...], as_json: bool, seconds: float,
               rt: bool, plant_mode: str, pin: bool, plant_rt: bool | None) -> None:
    """The real-time loop at its configured rate against the virtual plant.

    Ctrl-C ends the run early (fade-out, zero current) and still reports."""
    from ..bench.loop import run_loop_bench

    if plant_mode == "thread" and plant_rt:
        raise click.UsageError("--plant-rt needs --plant process")
    if plant_rt is None:  # a starved plant process stalls like no motor does
        plant_rt = rt and plant_mode == "process"
    # the loop alone unless asked (sim.toml has the link on): --set link.enabled=true
    cfg, profile = load(config_path, ("link.enabled=false", *sets))
    sys.setswitchinterval(0.0005)  # let the loop thread win the GIL within half a period
    result = run_loop_bench(cfg, profile, seconds=seconds, realtime=rt,
                            plant="thread" if plant_mode == "thread" else "process", pin=pin,
                            plant_realtime=plant_rt, stop=stop_on_signals())
    if sets:
        result["overrides"] = list(sets)
    if as_json:
        click.echo(json.dumps(result, indent=1))
    else:
        for k, v in result.items():
            click.echo(f"{k:<26} {v}")
    if result["faults"]:
        sys.exit(EXIT_TRIPPED)  # the loop faulted: the run is not a measurement of health


@bench.command("faults")
@_config_option
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
@click.option("--only", multiple=True, metavar="ROW",
              help="Run only this row (repeatable); a wrong name lists the rows.")
def bench_faults(config_path: str, as_json: bool, only: tuple[str, ...]) -> None:
    """The fault-injection matrix on the plant: detection, state, peak force, pass/fail.
    The link-* rows run through a real zenoh session on loopback, the sigkill-real-* rows
    kill a real appliance process with SIGKILL: both in wall time."""
    from ..bench.faults import rows, run_row, table
    from ..bench.killrows import NAMES as KILL_ROWS
    from ..bench.killrows import run_kill_rows
    from ..bench.linkrows import NAMES as LINK_ROWS
    from ..bench.linkrows import run_link_rows

    cfg, profile = _load(config_path)
    every = rows(cfg, profile)
    names = [*(r.name for r in every), *LINK_ROWS, *KILL_ROWS]
    unknown = [name for name in only if name not in names]
    if unknown:
        raise click.BadParameter(f"no such row: {', '.join(unknown)}; the rows are: "
                                 + ", ".join(names), param_hint="--only")
    selected = [r for r in every if not only or r.name in only]
    linked = [n for n in LINK_ROWS if not only or n in only]
    killed = [n for n in KILL_ROWS if not only or n in only]
    results = []
    with click.progressbar(length=len(selected) + len(linked) + len(killed), label="faults",
                           file=sys.stderr) as bar:
        for row in selected:
            results.append(run_row(cfg, profile, row))
            bar.update(1)
        if linked:
            results += run_link_rows(cfg, profile, only=tuple(linked), progress=bar.update)
        if killed:
            results += run_kill_rows(cfg, profile, only=tuple(killed), progress=bar.update)
    if as_json:
        click.echo(json.dumps({"command": "qdd bench faults " + " ".join(sys.argv[3:]),
                               "faults": [r.as_json() for r in results]}, indent=1))
    else:
        click.echo(table(results))
    if not all(r.passed for r in results):
        sys.exit(1)


@bench.command("link")
@_config_option
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
@click.option("--seconds", type=click.FloatRange(0.5, 600.0), default=5.0, show_default=True,
              help="Telemetry run per rate.")
@click.option("--commands", type=click.IntRange(1, 100000), default=200, show_default=True,
              help="Command round trips.")
def bench_link(config_path: str, as_json: bool, seconds: float, commands: int) -> None:
    """The remote link on loopback: telemetry latency and drops at 100 and 1000 Hz, and the
    command round trip against a real appliance."""
    from ..bench.link import run_link_bench, table

    cfg, profile = _load(config_path)
    sys.setswitchinterval(0.0005)
    result = run_link_bench(cfg, profile, seconds=seconds, commands=commands)
    if as_json:
        click.echo(json.dumps({"command": "qdd bench link " + " ".join(sys.argv[3:]),
                               **result}, indent=1))
    else:
        click.echo(table(result))


@bench.command("soak")
@_config_option
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
@click.option("--hours", type=click.FloatRange(0.0, 24.0, min_open=True), default=1.0,
              show_default=True, help="Simulated hours (lockstep: about 5x faster here).")
@click.option("--seed", type=int, default=1, show_default=True,
              help="Seeds the plant and the script (what happens when).")
@click.option("--fault-every", "fault_every_s", type=click.FloatRange(1.0, 3600.0),
              default=180.0, show_default=True,
              help="Mean simulated seconds between injected faults.")
@click.option("--command-every", "command_every_s", type=click.FloatRange(0.1, 3600.0),
              default=20.0, show_default=True,
              help="Mean simulated seconds between operator commands.")
def bench_soak(config_path: str, as_json: bool, hours: float, seed: int,
               fault_every_s: float, command_every_s: float) -> None:
    """A long lockstep run: breathing, setpoint changes, commands, a random fault every few
    minutes and resets, the safety invariants checked every tick, the event log checked
    complete at the end. Exits 1 on any violation."""
    from ..bench.soak import run_soak, table

    cfg, profile = _load(config_path)
    seconds = hours * 3600.0
    with click.progressbar(length=int(seconds), label="soak (simulated s)",
                           file=sys.stderr) as bar:
        report = run_soak(cfg, profile, seconds=seconds, seed=seed,
                          fault_every_s=fault_every_s, command_every_s=command_every_s,
                          progress=lambda s: bar.update(round(s)))
    if as_json:
        click.echo(json.dumps({"command": "qdd bench soak " + " ".join(sys.argv[3:]),
                               **report.as_json()}, indent=1))
    else:
        click.echo(table(report))
    if not report.passed:
        sys.exit(1)
