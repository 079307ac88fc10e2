"""``qdd monitor``, ``qdd cmd``, ``qdd param``, ``qdd bridge udp``: the far end of the link.

Parsing only; the work is done by :mod:`qdd_appliance.link.station.operator`,
:mod:`~qdd_appliance.link.station.monitor`, :mod:`~qdd_appliance.link.station.view` and
:mod:`~qdd_appliance.link.station.bridge`. :func:`register` adds the commands to the
``qdd`` group; :data:`link_cli` is the same commands as a group of their own.

Every command takes the link options: ``--connect ENDPOINT`` (repeatable;
default ``tcp/127.0.0.1:7447``), ``--mode peer|client``, ``--profile
normal|high-latency``, ``--signing-key FILE`` (32 bytes, or 64 hex digits) and
``--name`` (the operator's presence name).
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import click

from ..config.profilefile import load_profile_file
from ..control.forceprofile import ForceProfile
from ..errors import ConfigError, LinkError
from ..link.dialect import qdd as mav2
from ..link.profilewire import MAX_SEGMENTS
from ..link.station.bridge import UdpBridge, parse_hostport
from ..link.station.requests import (
    COMMANDS,
    PROFILE_ACTION,
    CommandResult,
    NoReply,
    ParamSetResult,
    ParamValue,
    UnknownParam,
    command_params,
)
from ..link.station.view import Views
from .fleet import fleet
from .linkopts import (
    EXIT_CODES_HELP,
    EXIT_FAILED,
    EXIT_LINK,
    EXIT_NO_ANSWER,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_USAGE,
    fail,
    link_options,
    open_operator,
    options,
    stop_on_signals,
)

# --- qdd monitor --------------------------------------------------------------------------

@click.command("monitor", epilog=EXIT_CODES_HELP)
@click.option("--device", "devices", multiple=True, metavar="D",
              help="Watch this device (repeatable; default: every device).")
@click.option("--once", is_flag=True,
              help="Print one snapshot per device and exit (6 if a device never showed).")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per device and line.")
@click.option("--wait", type=click.FloatRange(0.1, 600.0), default=5.0, show_default=True,
              help="With --once: how long to wait for the devices.")
@click.option("--passive", is_flag=True,
              help="Watch only: no presence token, no heartbeats (always so with --once).")
@click.option("--duration", type=click.FloatRange(0.0, None),
              help="Live: stop after this many seconds (default: until Ctrl-C).")
@click.option("--since", "since_seq", type=click.IntRange(0, None), default=0,
              help="The last event seq you have (a returning operator): only the events "
                   "after it are recovered from the appliance's event log.")
@link_options
def monitor(devices: tuple[str, ...], once: bool, as_json: bool, wait: float, passive: bool,
            duration: float | None, since_seq: int, **kw: Any) -> None:
    """A live view of one or many appliances: state, force, position, faults, last event.

    Live, the monitor is an operator station: it declares its presence and sends
    each device it sees a 1 Hz heartbeat, which the appliance's link-loss policy
    watches (so closing the last monitor is losing the link). --once and
    --passive only watch. Events missed while away (before this monitor started, or in
    a gap on reconnect) are recovered from the appliance's event log and counted on
    stderr.
    """
    opts = options(kw)
    passive = passive or once
    op = open_operator(opts, passive=passive, name=f"monitor-{os.getpid()}")
    try:
        with op.monitor(list(devices), since=since_seq,
                        say=lambda text: click.echo(text, err=True)) as mon:
            views = Views()
            if once:
                code = _snapshot(mon.get, views, devices, wait)
                for v in sorted(views.devices.values(), key=lambda v: v.device):
                    now = time.monotonic()
                    click.echo(json.dumps(v.as_json(now)) if as_json else v.line(now))
                sys.exit(code)
            for d in devices:
                op.attach(d)
            with stop_on_signals() as stop:
                timer = threading.Timer(math.inf if duration is None else duration, stop.set)
                timer.daemon = True
                if duration is not None:
                    timer.start()
                try:
                    _live(mon.get, views, as_json, stop,
                          on_new=None if passive else op.attach)
                finally:
                    timer.cancel()
    except LinkError as exc:
        fail(str(exc), EXIT_LINK)
    finally:
        op.close()


def _snapshot(get: Callable[[float], Any], views: Views, devices: Sequence[str],
              wait: float) -> int:
    """Collect until every named device (or, for all, the devices seen in one heartbeat
    period after the first) is complete, or ``wait`` runs out; the exit code."""
    deadline = time.monotonic() + wait
    settle: float | None = None
    while (now := time.monotonic()) < deadline:
        complete = {d for d, v in views.devices.items() if v.complete}
        if devices and complete >= set(devices):
            return EXIT_OK
        if not devices and complete:
            settle = now + 1.2 if settle is None else settle
            if now >= settle and complete == set(views.devices):
                return EXIT_OK
        r = get(min(0.1, deadline - now))
        if r is not None:
            views.update(r)
    missing = set(devices) - {d for d, v in views.devices.items() if v.complete}
    if not devices and any(v.complete for v in views.devices.values()):
        return EXIT_OK
    names = ", ".join(sorted(missing)) or "any device"
    click.echo(f"error: no telemetry from {names} within {wait:g} s", err=True)
    return EXIT_NO_ANSWER


def _live(get: Callable[[float], Any], views: Views, as_json: bool, stop: threading.Event,
          *, on_new: Callable[[str], None] | None) -> None:
    """Redraw on a terminal (4 Hz), else print every device's line once a second;
    ``on_new`` is told of each device when it is first seen."""
    tty = sys.stdout.isatty() and not as_json
    period = 0.25 if tty else 1.0
    next_draw = time.monotonic() + period
    while not stop.is_set():
        r = get(0.05)
        if r is not None:
            new = r.device not in views.devices
            views.update(r)
            if new and on_new is not None:
                on_new(r.device)
        if time.monotonic() < next_draw:
            continue
        next_draw += period
        shown = sorted(views.devices.values(), key=lambda v: v.device)
        now = time.monotonic()
        lines = [json.dumps(v.as_json(now)) if as_json else v.line(now) for v in shown]
        if tty:  # redraw in place
            click.echo("\x1b[H\x1b[2J" + "\n".join(lines))
        elif lines:
            click.echo("\n".join(lines))


# --- qdd cmd ------------------------------------------------------------------------------

_EXIT_BY_RESULT = {
    mav2.MAV_RESULT_ACCEPTED: EXIT_OK,
    mav2.MAV_RESULT_TEMPORARILY_REJECTED: EXIT_REFUSED,
    mav2.MAV_RESULT_DENIED: EXIT_REFUSED,
    6: EXIT_REFUSED,  # MAV_RESULT_CANCELLED
    mav2.MAV_RESULT_FAILED: EXIT_FAILED,
    mav2.MAV_RESULT_UNSUPPORTED: EXIT_FAILED,
}


@click.command("cmd", epilog=EXIT_CODES_HELP)
@click.argument("device")
@click.argument("action", type=click.Choice([*COMMANDS, PROFILE_ACTION]))
@click.argument("value", required=False)
@click.option("--expiry", type=click.FloatRange(0.01, 3600.0), default=10.0,
              show_default=True, help="Seconds after which the appliance must not run it.")
@click.option("--retries", type=click.IntRange(0, 255), default=3, show_default=True,
              help="Re-sends after the first copy when no final ack comes within "
                   "--timeout (the same request id: run once, acked again).")
@click.option("--timeout", type=click.FloatRange(0.01, 600.0), default=1.0,
              show_default=True, help="Seconds to wait for an ack before each re-send.")
@click.option("--in", "run_in", type=click.FloatRange(0.0, 3600.0),
              help="Time tag: the appliance runs it this many seconds after it is sent "
                   "(it waits acked IN_PROGRESS; a newer one of its kind supersedes it). "
                   "Must be less than --expiry; not for estop.")
@click.option("--json", "as_json", is_flag=True, help="The result as one JSON object.")
@link_options
def cmd(device: str, action: str, value: str | None, expiry: float, retries: int,
        timeout: float, run_in: float | None, as_json: bool, **kw: Any) -> None:
    """Send a command (arm [N], disarm, set-force N, release, retract, estop, reset,
    set-zero [position|force], profile FILE, stop-profile) and wait for its ack,
    re-sending on silence. profile FILE (TOML or CSV, as qdd bench force --profile)
    uploads a force profile and plays it; the appliance checks it against its bounds
    first, and a refusal (exit 4) gives its reason."""
    opts = options(kw)
    profile = _profile_arg(action, value)
    op = open_operator(opts, passive=True)  # a one-shot: no presence, no heartbeats
    not_before = None if run_in is None else time.time() + run_in
    try:
        if profile is not None:
            res = op.send_profile(device, profile, expiry_s=expiry, retries=retries,
                                  timeout=timeout, not_before=not_before)
        else:
            res = op.send_command(device, action, value, expiry_s=expiry, retries=retries,
                                  timeout=timeout, not_before=not_before)
    except ConfigError as exc:
        fail(str(exc), EXIT_USAGE)
    except LinkError as exc:
        fail(str(exc), EXIT_LINK)
    finally:
        op.close()
    _report(res, device, action, as_json)


def _profile_arg(action: str, value: str | None) -> ForceProfile | None:
    """The profile FILE of ``profile FILE`` (None for another action); a bad value or
    file is a usage error, before any I/O on the link."""
    try:
        if action != PROFILE_ACTION:
            command_params(action, value)
            return None
        if value is None:
            raise LinkError("profile needs a FILE (TOML or CSV)")
        profile = load_profile_file(value)
        if len(profile.segments) > MAX_SEGMENTS:
            raise LinkError(f"{value}: {len(profile.segments)} segments; the link carries "
                            f"at most {MAX_SEGMENTS} (a CSV: at most {MAX_SEGMENTS + 1} rows)")
        return profile
    except (ConfigError, LinkError) as exc:
        fail(str(exc), EXIT_USAGE)


def _report(res: CommandResult, device: str, action: str, as_json: bool) -> None:
    code = EXIT_NO_ANSWER if res.result is None else _EXIT_BY_RESULT.get(res.result,
                                                                         EXIT_FAILED)
    if as_json:
        click.echo(json.dumps({"device": device, "command": action, "outcome": res.outcome,
                               "result": res.result, "reason": res.reason, "text": res.text,
                               "request_id": res.request_id, "attempts": res.attempts,
                               "in_progress": res.in_progress,
                               "rtt_s": None if math.isnan(res.rtt_s) else res.rtt_s}))
    if code == EXIT_OK:
        if not as_json:
            click.echo(res.describe())
    else:
        click.echo(f"error: {res.describe()}", err=True)
    sys.exit(code)


# --- qdd param ----------------------------------------------------------------------------

@click.command("param", epilog=EXIT_CODES_HELP)
@click.argument("device")
@click.argument("action", type=click.Choice(["list", "get", "set"]))
@click.argument("name", required=False)
@click.argument("value", required=False, type=float)
@click.option("--timeout", type=click.FloatRange(0.01, 600.0), default=1.0,
              show_default=True, help="Seconds of silence before a re-request.")
@click.option("--retries", type=click.IntRange(0, 100), default=3, show_default=True,
              help="Re-requests after the first when --timeout passes in silence (list: "
                   "rounds asking for the missing indices).")
@click.option("--json", "as_json", is_flag=True, help="JSON on stdout.")
@link_options
def param(device: str, action: str, name: str | None, value: float | None, timeout: float,
          retries: int, as_json: bool, **kw: Any) -> None:
    """The appliance's parameters (MAVLink parameter protocol): list, get NAME,
    set NAME VALUE (exit 4 with the appliance's reason if it refuses, or if it has
    no parameter NAME)."""
    wants = {"list": (False, False), "get": (True, False), "set": (True, True)}[action]
    if (name is not None, value is not None) != wants:
        usage = {"list": "list", "get": "get NAME", "set": "set NAME VALUE"}[action]
        fail(f"usage: qdd param DEVICE {usage}", EXIT_USAGE)
    op = open_operator(options(kw), passive=True)
    try:
        if action == "list":
            _print_params(op.param_list(device, timeout=timeout, retries=retries), as_json)
        elif action == "get":
            assert name is not None
            _print_params([op.param_get(device, name, timeout=timeout, retries=retries)],
                          as_json)
        else:
            assert name is not None and value is not None
            _print_set(op.param_set(device, name, value, timeout=timeout, retries=retries),
                       as_json)
    except UnknownParam as exc:
        fail(str(exc), EXIT_REFUSED)
    except NoReply as exc:
        fail(str(exc), EXIT_NO_ANSWER)
    except (ConfigError, LinkError) as exc:
        fail(str(exc), EXIT_USAGE)
    finally:
        op.close()


def _print_params(values: Sequence[ParamValue], as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps({p.name: p.value for p in values}, indent=1))
        return
    for p in values:
        click.echo(f"{p.name:<16} {p.value:g}" if len(values) > 1 else f"{p.name} {p.value:g}")


def _print_set(r: ParamSetResult, as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps({"name": r.name, "requested": r.requested, "value": r.value,
                               "accepted": r.accepted, "text": r.text}))
    if r.accepted:
        if not as_json:
            click.echo(f"{r.name} {r.value:g}")
        return
    why = f": {r.text}" if r.text else ""
    fail(f"{r.name} = {r.requested:g} refused, still {r.value:g}{why}", EXIT_REFUSED)


# --- qdd bridge udp -----------------------------------------------------------------------

@click.group("bridge")
def bridge() -> None:
    """Relay an appliance's MAVLink to other transports (for MAVProxy, QGroundControl)."""


@bridge.command("udp", epilog=EXIT_CODES_HELP)
@click.argument("hostport", metavar="HOST:PORT", default="127.0.0.1:14550")
@click.option("--device", required=True, help="The appliance to relay.")
@click.option("--duration", type=click.FloatRange(0.0, None),
              help="Stop after this many seconds (default: until Ctrl-C).")
@link_options
def bridge_udp(hostport: str, device: str, duration: float | None, **kw: Any) -> None:
    """Telemetry, events and acks to HOST:PORT as UDP datagrams; COMMAND_LONG, PARAM_*
    and HEARTBEAT from there to the appliance. Sends only to, and hears only from,
    HOST:PORT."""
    opts = options(kw)
    try:
        host, port = parse_hostport(hostport)
    except LinkError as exc:
        fail(str(exc), EXIT_USAGE)
    # present (token) but silent: the ground station's own heartbeats go through the bridge
    op = open_operator(opts, passive=False, name=f"bridge-{device}")
    try:
        with UdpBridge(op.session, device, host, port, operator=op.name) as br, \
                stop_on_signals() as stop:
            click.echo(f"bridging {device} <-> udp {br.peer_address[0]}:{br.peer_address[1]} "
                       f"(from {br.local_address[0]}:{br.local_address[1]})", err=True)
            stop.wait(duration)
            click.echo(json.dumps(br.stats().as_json()), err=True)
    except (ConfigError, LinkError) as exc:
        fail(str(exc), EXIT_USAGE if isinstance(exc, ConfigError) else EXIT_LINK)
    finally:
        op.close()


LINK_COMMANDS: tuple[click.Command, ...] = (monitor, cmd, param, bridge, fleet)


def register(group: click.Group) -> None:
    """Add ``monitor``, ``cmd``, ``param``, ``bridge`` and ``fleet`` to ``group``."""
    for command in LINK_COMMANDS:
        group.add_command(command)


@click.group(context_settings={"help_option_names": ["-h", "--help"]}, epilog=EXIT_CODES_HELP)
def link_cli() -> None:
    """The link commands on their own (``python -m qdd_appliance.cli.link``)."""


register(link_cli)

if __name__ == "__main__":
    link_cli()

__all__ = ["LINK_COMMANDS", "link_cli", "register"]
