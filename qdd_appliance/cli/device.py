"""``qdd status``, ``qdd safe-stop`` and ``qdd can dump``: the motor and the bus.

Nothing heavy at import: safe-stop is what systemd runs to put the motor at zero after a
crash, so it must reach its first frame fast (numpy, zenoh and the appliance load only
for the commands that run it)."""

from __future__ import annotations

import json
import struct
import sys
import threading
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import can
import click
from can.io.blf import BLFParseError

from ..app.exitcodes import EXIT_CONFIG
from ..config.app import collect_config
from ..errors import ConfigError, QddError
from ..hardware.candump import DumpPrinter, dump_bus
from ..protocol.profiles import load_profile
from .common import EXIT_CODES_HELP, config_options, fail, load, say, stop_on_signals

# --- the motor and the bus -------------------------------------------------------------


@click.command(epilog=EXIT_CODES_HELP)
@config_options
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def status(config_path: str, sets: tuple[str, ...], as_json: bool) -> None:
    """Read the motor's status once: position, speed, current, temperature, error code.

    It listens first; only if no status comes it sends zero current, which the
    motor answers. With a sim config it asks a short-lived in-process plant.
    """
    from ..app.motorstatus import status_from_config

    cfg, profile = load(config_path, sets)
    try:
        st, queried = status_from_config(cfg, profile)
    except QddError as exc:
        fail(exc)
    r = cfg.geometry.pulley_radius_m
    fields = {
        "motor_id": st.motor_id, "position_rad": st.position_rad,
        "position_mm": st.position_rad * r * 1000, "velocity_rad_s": st.velocity_rad_s,
        "current_a": st.current_a, "temperature_c": st.temperature_c,
        "error_code": st.error_code, "error": profile.error_name(st.error_code),
        "queried_with_zero_current": queried,
    }
    if as_json:
        click.echo(json.dumps(fields, indent=2))
    else:
        click.echo(f"motor {st.motor_id} ({st.motor_id:#04x}) on {cfg.bus.interface}:"
                   f"{cfg.bus.channel}, profile {profile.name}"
                   f"{' (in-process virtual plant)' if cfg.sim.enabled else ''}")
        click.echo(f"  position     {st.position_rad:+.4f} rad  ({fields['position_mm']:.2f} mm "
                   f"at the belt)")
        click.echo(f"  speed        {st.velocity_rad_s:+.3f} rad/s")
        click.echo(f"  current      {st.current_a:+.3f} A")
        click.echo(f"  temperature  {st.temperature_c:.1f} C")
        click.echo(f"  error        {st.error_code} ({fields['error']})")
    if st.error_code:
        click.echo(f"error: motor reports error {st.error_code}: {fields['error']}", err=True)
        sys.exit(1)


@click.command("safe-stop", epilog=f"{EXIT_CODES_HELP} 7 (safe-stop): the zero frames went "
              "out, but no status from the motor confirmed zero current.")
@config_options
@click.option("--frames", type=click.IntRange(1, 100), default=3, show_default=True,
              help="Zero-current frames to send, 10 ms apart.")
@click.option("--confirm", "confirm_s", type=click.FloatRange(0.01, 10.0), default=0.5,
              show_default=True,
              help="Seconds to wait for the motor's status at zero current after them.")
def safe_stop_cmd(config_path: str, sets: tuple[str, ...], frames: int,
                  confirm_s: float) -> None:
    """Command zero current from a separate process (systemd's ExecStopPost).

    Only [bus] and [motor] must be valid: a problem elsewhere in the config is
    reported and does not stop the motor from being stopped. Exit 0 when the motor's
    status confirmed zero current after the frames, 7 when the frames went out but no
    status confirmed it (no answer, or current still flowing), 3 when the bus cannot be
    used. With a sim config a virtual plant runs in this process, as for qdd status.
    """
    from contextlib import nullcontext

    from ..app.exitcodes import EXIT_NOT_CONFIRMED
    from ..hardware.safestop import INTERVAL_S, safe_stop_confirmed

    try:
        cfg, problems = collect_config(config_path, overrides=sets)
    except QddError as exc:
        fail(exc)
    blocking = [p for p in problems if p.key.split(".")[0] in ("", "bus", "motor")]
    for p in problems:
        click.echo(f"{'error' if p in blocking else 'warning (ignored)'}: {p}", err=True)
    if blocking:
        sys.exit(EXIT_CONFIG)
    try:
        profile = load_profile(cfg.motor.profile)
        if cfg.sim.enabled:  # the plant exists only in a process: this one
            from ..app.configured import configured_motor
            plant: Any = configured_motor(cfg, profile, clock=time.monotonic)
        else:  # the device: nothing heavy on the path systemd runs after a crash
            plant = nullcontext()
        with plant:
            res = safe_stop_confirmed(cfg.bus, profile, cfg.motor.motor_id, frames=frames,
                                      interval_s=INTERVAL_S, confirm_s=confirm_s)
    except QddError as exc:
        fail(exc)
    click.echo(f"safe-stop: {res.sent}/{frames} zero-current frames sent to motor "
               f"{cfg.motor.motor_id} on {cfg.bus.interface}:{cfg.bus.channel}"
               + (f" (and {res.queries} more, asking for its status)" if res.queries else ""))
    if not res.confirmed:
        click.echo(f"error: zero current not confirmed: {res.why}", err=True)
        sys.exit(EXIT_NOT_CONFIRMED)
    assert res.status is not None
    click.echo(f"safe-stop: confirmed: the motor reports {res.status.current_a:+.2f} A")


@click.group("can")
def can_group() -> None:
    """The CAN bus."""


@can_group.command("dump", epilog=EXIT_CODES_HELP)
@config_options
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True),
              help="Stop after this many seconds [default: until Ctrl-C].")
@click.option("--count", "-n", type=click.IntRange(min=1), help="Stop after N frames.")
@click.option("--lockstep", is_flag=True, help="Sim only: the appliance in simulated time.")
@click.option("--file", "log_file", type=click.Path(exists=True, dir_okay=False),
              help="Decode a python-can log (e.g. from `qdd run --can-log`) instead.")
def can_dump(config_path: str, sets: tuple[str, ...], duration: float | None,
             count: int | None, lockstep: bool, log_file: str | None) -> None:
    """Print every CAN frame decoded with the motor's profile: command, status, or raw.

    The virtual bus only carries traffic inside one process, so with a sim config
    this runs the appliance on the in-process plant and dumps its traffic. To
    capture a sim run for later, use `qdd run --can-log FILE` (or `qdd record`)
    and `qdd can dump --file FILE`.
    """
    from ..app.runner import RunOptions, open_on, run_session

    cfg, profile = load(config_path, sets)
    stop = stop_on_signals()
    printer = DumpPrinter(profile, click.echo, limit=count, on_limit=stop.set)
    if log_file:
        _dump_file(Path(log_file), printer, stop)
        return
    if cfg.sim.enabled:
        say(f"can dump: {cfg.bus.interface}:{cfg.bus.channel} is in-process only; "
             f"running the appliance on the virtual plant for traffic")
        result = run_session(cfg, profile, RunOptions(duration, lockstep), stop,
                             taps=[printer], say=say)
        say(f"{printer.count} frames; {result.reason}")
        sys.exit(result.code)
    with ExitStack() as stack:
        try:
            dump_bus(open_on(stack, cfg), printer, stop, duration)
        except QddError as exc:
            fail(exc)
    say(f"{printer.count} frames")


def _dump_file(path: Path, printer: DumpPrinter, stop: threading.Event) -> None:
    """Every frame of a CAN log; a file that is not one (unreadable, garbage, empty, or
    text with no frame lines) exits 2 with the reason, never a traceback or a silent 0."""
    frames = 0
    try:
        reader = iter(can.LogReader(str(path)))
        while not stop.is_set():
            try:
                msg = next(reader)
            except StopIteration:
                break
            frames += 1
            printer.on_message_received(msg)
    except (ValueError, OSError, can.CanError, BLFParseError, struct.error) as exc:
        detail = str(exc) or type(exc).__name__  # what the readers raise on garbage
        fail(ConfigError(f"not a readable CAN log ({path.suffix or 'no suffix'}): {detail}",
                         source=str(path)))
    if frames == 0:
        fail(ConfigError(f"no CAN frames in the file: empty, or not a {path.suffix or ''} "
                         "CAN log (qdd record and qdd run --can-log write .asc or .blf)",
                         source=str(path)))


__all__ = ["can_group", "safe_stop_cmd", "status"]
