"""``qdd fleet``: every appliance reachable from here, on one console (parsing only; the
work is :func:`qdd_appliance.link.station.fleet.survey`)."""

from __future__ import annotations

import json
import os
import sys
from typing import Any

import click

from ..errors import LinkError
from ..link.station.fleet import survey
from .linkopts import (
    EXIT_CODES_HELP,
    EXIT_LINK,
    EXIT_NO_ANSWER,
    fail,
    link_options,
    open_operator,
    options,
)


@click.command("fleet", epilog=EXIT_CODES_HELP)
@click.option("--json", "as_json", is_flag=True, help="One JSON list of the appliances.")
@click.option("--wait", type=click.FloatRange(0.1, 600.0), default=5.0, show_default=True,
              help="How long to wait for every present appliance's telemetry.")
@link_options
def fleet(as_json: bool, wait: float, **kw: Any) -> None:
    """List every appliance: presence, state, force, setpoint, faults, the age of the
    figures and link health (link ok, operators, state-query round trip). Exit 6 when
    none answers. Watch only: no presence token, no heartbeats."""
    op = open_operator(options(kw), passive=True, name=f"fleet-{os.getpid()}")
    try:
        with op.monitor() as mon:
            entries = survey(op.session, mon, wait_s=wait)
    except LinkError as exc:
        fail(str(exc), EXIT_LINK)
    finally:
        op.close()
    if as_json:
        click.echo(json.dumps(entries))
    else:
        for e in entries:
            force = "-" if e.get("force_n") is None else f"{e['force_n']:.2f} N"
            click.echo(f"{e['device']:<12} {e.get('state', '?'):<10} F={force:<9} "
                       f"present={'yes' if e['present'] else 'no'} "
                       f"link_ok={e['link_ok']} operators={e['operators']}")
    if not entries:
        click.echo("error: no appliance answered", err=True)
        sys.exit(EXIT_NO_ANSWER)


__all__ = ["fleet"]
