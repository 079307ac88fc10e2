"""``qdd rig ...``: the paper's tissue platform (an AK80-9 on a lead screw) on its own."""

from __future__ import annotations

import dataclasses
import json

import click

from ..errors import QddError
from .common import EXIT_CODES_HELP, config_options, fail, load, stop_on_signals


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
