"""``qdd rig ...``: the paper's tissue platform (an AK80-9 on a lead screw) on its own."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ..app.exitcodes import EXIT_TRIPPED
from ..errors import QddError
from .common import (
    EXIT_CODES_HELP,
    config_options,
    fail,
    load,
    parse_targets,
    say,
    stop_on_signals,
)
from .linkopts import LinkOptions, link_options, open_operator, options

if TYPE_CHECKING:
    from ..bench.protocolremote import LinkedAppliance

#: bench.protocol's names, kept here so that --help loads no bench (tests/test_rig_protocol.py
#: checks that they agree)
PROTOCOL_SCENARIOS = ("breathing", "sudden")
PROTOCOL_ROLES = ("default", "paper", "sensorless")
PROTOCOL_TISSUES = ("porcine", "phantom")


@click.group()
def rig() -> None:
    """The tissue platform: play the paper's motion profiles through its driver."""


@rig.command("run", epilog=EXIT_CODES_HELP)
@config_options
@click.option("--profile", "spec", required=True, metavar="breathing|sudden|FILE",
              help="breathing (9.9 mm at 14.6 cycles/min), sudden (20 mm in 0.25 s up and "
                   "0.25 s down) or a CSV of t_s,position_mm.")
@click.option("--cycles", type=int, default=1, show_default=True,
              help="How many times the profile is played.")
@click.option("--lockstep", is_flag=True,
              help="Sim config: the virtual AK80-9 in simulated time, as fast as the CPU "
                   "allows (default: real time).")
@click.option("--json", "as_json", is_flag=True, help="The result as JSON on stdout.")
def rig_run(config_path: str, sets: tuple[str, ...], spec: str, cycles: int, lockstep: bool,
            as_json: bool) -> None:
    """Home the platform where it stands, play the profile, report its tracking error.
    A profile outside [platform]'s soft limits is refused before anything moves (exit 2).
    With a sim config a virtual AK80-9 answers on platform.id; on the device
    platform.enabled must be true. Every exit leaves the platform at zero current."""
    from ..app.platformrun import run_rig  # the plant and the driver load only here

    cfg, _ = load(config_path, sets)
    stop = stop_on_signals()
    try:
        result = run_rig(cfg, spec, cycles, lockstep=lockstep, stop=stop)
    except QddError as exc:
        fail(exc)
    if as_json:
        out = dataclasses.asdict(result)
        out["last_command"] = str(result.last_command)
        click.echo(json.dumps(out))
    else:
        click.echo(result.line())
        click.echo(f"last frame on the bus: {result.last_command}", err=True)


@rig.command("protocol", epilog=EXIT_CODES_HELP)
@config_options
@click.option("--scenario", type=click.Choice([*PROTOCOL_SCENARIOS, "all"]), default="all",
              show_default=True, help="Breathing (at each target), the sudden 20 mm "
                                      "movement (at 5 N), or both, as the paper ran them.")
@click.option("--targets", default="2.5,5,10,15", show_default=True,
              help="Breathing targets (N, comma-separated; the paper's four).")
@click.option("--trials", type=click.IntRange(1, 20), default=3, show_default=True,
              help="Trials per target (seeds 1..N), as the paper's n = 3.")
@click.option("--role", type=click.Choice(PROTOCOL_ROLES), default="default",
              show_default=True, help="The controller, as bench force's roles: the "
                                      "appliance's default, the paper's PID @142.8 Hz on the "
                                      "FT300, or the default without the FT300.")
@click.option("--tissue", type=click.Choice(PROTOCOL_TISSUES), default="porcine",
              show_default=True, help="The tissue on the platform.")
@click.option("--on-trip", type=click.Choice(["stop", "continue"]), default="stop",
              show_default=True, help="After a trial that trips (recorded as tripped): end "
                                      "the protocol there, or go on with the next trial.")
@click.option("--overwrite", is_flag=True, help="Replace recordings already in OUT_DIR.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
@click.option("--remote", is_flag=True,
              help="Against a running appliance, in real time (implied by a config without "
                   "the virtual plant): the platform driven on the CAN bus, the appliance "
                   "commanded over the link (set-force, arm, release), its telemetry "
                   "recorded.")
@click.option("--device", help="With --remote: the appliance's link.device [default: the "
                               "config's].")
@link_options
@click.argument("out_dir", type=click.Path(file_okay=False))
def rig_protocol(config_path: str, sets: tuple[str, ...], scenario: str, targets: str,
                 trials: int, role: str, tissue: str, on_trip: str, overwrite: bool,
                 as_json: bool, remote: bool, device: str | None, out_dir: str,
                 **link: Any) -> None:
    """The paper's protocol, each target n trials, one recording per trial in
    OUT_DIR/<scenario>-<target>N-trial<seed> (qdd plot opens each), and a summary like the
    paper's table (OUT_DIR/summary.csv, printed). With a sim config it is qdd bench force's
    trial in lockstep (the same numbers for the same seeds). --remote (or a config without
    the virtual plant): against the running appliance in real time; every exit sends it
    release and disarm and leaves the platform at zero current. A target above the force
    limit is refused before anything runs (exit 2); a trip exits 1."""
    from ..bench.protocol import ProtocolSpec, run_protocol
    from ..bench.protocolremote import run_remote_protocol
    from ..bench.protocoltable import table, write_summary

    levels = parse_targets(targets)
    cfg, profile = load(config_path, sets)
    spec = ProtocolSpec(PROTOCOL_SCENARIOS if scenario == "all" else (scenario,), levels,
                        trials, role, tissue, on_trip)
    out = Path(out_dir)
    stop = stop_on_signals()
    total = trials * sum(len(levels) if s == "breathing" else 1 for s in spec.scenarios)
    opts = options(link)
    name = device or cfg.link.session.device
    try:
        with click.progressbar(length=total, label="trials", file=sys.stderr) as bar:
            if remote or not cfg.sim.enabled:
                result = run_remote_protocol(cfg, spec, out, lambda: _linked(opts, name),
                                             overwrite=overwrite, stop=stop,
                                             progress=bar.update, say=say)
            else:
                result = run_protocol(cfg, profile, spec, out, overwrite=overwrite,
                                      stop=stop, progress=bar.update)
        summary = write_summary(out, result.cases)
    except QddError as exc:
        fail(exc)
    if as_json:
        click.echo(json.dumps({"command": "qdd rig protocol " + " ".join(sys.argv[3:]),
                               "summary_file": str(summary), **result.as_json()}, indent=1))
        click.echo(table(result.cases), err=True)
    else:
        click.echo(table(result.cases))
    if result.stopped:
        click.echo(f"protocol ended early: {result.stopped}", err=True)
    click.echo(f"{len(result.trials)} recordings and {summary} in {out}", err=True)
    if result.tripped:
        sys.exit(EXIT_TRIPPED)


@contextlib.contextmanager
def _linked(opts: LinkOptions, device: str) -> Iterator[LinkedAppliance]:
    """The running appliance over the link: an operator (exit 2 or 3 if it cannot be
    opened) and the device's telemetry, both closed at the end."""
    from ..bench.protocolremote import linked

    operator = open_operator(opts, passive=False, name="rig-protocol")
    try:
        with linked(operator, device) as appliance:
            yield appliance
    finally:
        operator.close()
