"""The ``qdd`` command line: parse, build objects, call. Only the entry point imports it.

Every command that reads a configuration takes the same two options: ``--config``
and ``--set section.key=value`` (repeatable); ``QDD_<SECTION>_<KEY>`` variables sit
between the two. The logic lives in the modules each command calls.
"""

from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from .. import __version__
from ..app.exitcodes import EXIT_CONFIG
from ..config.layered import Override
from ..errors import QddError
from .common import (
    EXIT_CODES_HELP,
    config_options,
    fail,
    load,
    say,
    stop_on_signals,
)
from .device import can_group, safe_stop_cmd, status
from .setup import calibrate, config, plant, profiles

if TYPE_CHECKING:  # the appliance (numpy, scipy) loads only for the commands that run it:
    # `qdd safe-stop`, systemd's ExecStopPost after a crash, must put out its zero fast
    from ..app.heartbeat import Heartbeat
    from ..app.runner import RunResult
    from ..appliance.core import Snapshot

class _StatusLine:
    """The live status line on stderr: redrawn on a terminal, once a second otherwise."""

    def __init__(self) -> None:
        self._tty = sys.stderr.isatty()
        self._last = -1e9

    def __call__(self, snap: Snapshot) -> None:
        if self._tty:
            click.echo("\r" + snap.line(), nl=False, err=True)
        elif (now := time.monotonic()) - self._last >= 1.0:
            click.echo(snap.line(), err=True)
            self._last = now


def _report_end(result: RunResult) -> None:
    if result.last_command is not None:
        current = result.last_command_current_a or 0.0
        click.echo(f"\n{result.reason}; last frame on the bus: {result.last_command} "
                   f"(current {current:.3f} A)", err=True)
    elif result.reason:
        click.echo(result.reason, err=True)


def _heartbeat() -> Heartbeat:
    from ..app.heartbeat import Heartbeat
    from ..app.sdnotify import Notifier, NotifyError

    try:
        return Heartbeat(Notifier.from_env())
    except NotifyError as exc:
        fail(exc, EXIT_CONFIG)


def _force_override(force_n: float | None) -> list[Override]:
    return [] if force_n is None else [Override("control.force_n", repr(force_n), "--force")]


#: Commands in their own modules, imported only when named (``qdd bench ...``) or listed
#: (``qdd --help``): the link commands load zenoh and the MAVLink dialect, the benches
#: the appliance; ``qdd safe-stop`` and ``qdd status`` must not wait for either.
LAZY_COMMANDS = {
    "bench": "qdd_appliance.cli.bench:bench",
    "monitor": "qdd_appliance.cli.link:monitor",
    "cmd": "qdd_appliance.cli.link:cmd",
    "param": "qdd_appliance.cli.link:param",
    "bridge": "qdd_appliance.cli.link:bridge",
    "fleet": "qdd_appliance.cli.fleet:fleet",
    "rig": "qdd_appliance.cli.rig:rig",
}


class LazyGroup(click.Group):
    """A click group whose :data:`LAZY_COMMANDS` are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*super().list_commands(ctx), *LAZY_COMMANDS})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in LAZY_COMMANDS and cmd_name not in self.commands:
            module, _, attr = LAZY_COMMANDS[cmd_name].partition(":")
            command = getattr(importlib.import_module(module), attr)
            assert isinstance(command, click.Command)
            self.add_command(command, cmd_name)
        return super().get_command(ctx, cmd_name)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]},
             epilog=EXIT_CODES_HELP)
@click.version_option(__version__, prog_name="qdd")
def main() -> None:
    """qdd-appliance: force control for a compliant QDD ultrasound end-effector."""


# --- run, record, plot -----------------------------------------------------------------


def _run_options(f: Any) -> Any:
    f = click.option("--quiet", "-q", is_flag=True, help="No live status line.")(f)
    f = click.option("--lockstep", is_flag=True,
                     help="Simulated time, as fast as possible (sim only).")(f)
    f = click.option("--duration", type=click.FloatRange(min=0.0, min_open=True),
                     help="Stop after this many seconds.")(f)
    return click.option("--force", "force_n", type=float,
                        help="Contact force to hold (N); same as --set control.force_n=N.")(f)


@main.command(epilog=EXIT_CODES_HELP)
@config_options
@_run_options
@click.option("--can-log", type=click.Path(dir_okay=False),
              help="Record all CAN traffic (.asc, .blf, .log, .csv: python-can formats).")
def run(config_path: str, sets: tuple[str, ...], force_n: float | None,
        duration: float | None, lockstep: bool, quiet: bool, can_log: str | None) -> None:
    """Run the appliance: approach, make contact, hold force. Ctrl-C stops at zero current.

    Under systemd (NOTIFY_SOCKET set) it sends READY=1 once the loop runs and the
    motor has answered, WATCHDOG=1 while the loop is healthy, STATUS= lines, and
    STOPPING=1 at exit.
    """
    from ..app.runner import EventLog, RunOptions, make_logger, run_session

    cfg, profile = load(config_path, sets, _force_override(force_n))
    heartbeat = _heartbeat()
    try:
        taps = [make_logger(Path(can_log))] if can_log else []
    except QddError as exc:
        fail(exc)
    stop = stop_on_signals()
    result = run_session(cfg, profile, RunOptions(duration, lockstep), stop,
                         observers=[heartbeat, EventLog(say)], taps=taps,
                         show=None if quiet else _StatusLine(), say=say)
    heartbeat.stopping(result.reason)
    _report_end(result)
    sys.exit(result.code)


@main.command(epilog=EXIT_CODES_HELP)
@config_options
@_run_options
@click.option("--can-format", type=click.Choice(["asc", "blf"]), default="asc",
              show_default=True, help="python-can log format of the CAN traffic.")
@click.option("--overwrite", is_flag=True, help="Replace a recording already in OUT_DIR.")
@click.argument("out_dir", type=click.Path(file_okay=False))
def record(config_path: str, sets: tuple[str, ...], force_n: float | None,
           duration: float | None, lockstep: bool, quiet: bool, can_format: str,
           overwrite: bool, out_dir: str) -> None:
    """Run the appliance like `run` and record it into OUT_DIR.

    Writes state.csv (the appliance's state every control tick), the CAN traffic
    (can.asc or can.blf), meta.json and a copy of the config. README.md
    ("Recordings") documents the columns.
    """
    from ..app.recording import (
        EVENTS_FILE,
        FORMAT,
        STATE_FILE,
        StateRecorder,
        can_log_name,
        copy_config,
        prepare_dir,
        write_meta,
    )
    from ..app.runner import EventLog, RunOptions, make_logger, run_session

    cfg, profile = load(config_path, sets, _force_override(force_n))
    out = Path(out_dir)
    heartbeat = _heartbeat()
    try:
        prepare_dir(out, overwrite=overwrite)
        copy_config(out, cfg.source)
        recorder = StateRecorder(out / STATE_FILE, chunk=1000 if lockstep else None)
        logger = make_logger(out / can_log_name(can_format))
        events = _EventFile(out / EVENTS_FILE)
    except QddError as exc:
        fail(exc)
    stop = stop_on_signals()
    started = time.time()
    try:
        result = run_session(cfg, profile, RunOptions(duration, lockstep), stop,
                             observers=[recorder, heartbeat, EventLog(events.say)],
                             taps=[logger], show=None if quiet else _StatusLine(), say=say)
    finally:
        recorder.close()
        events.close()
    heartbeat.stopping(result.reason)
    write_meta(out, {
        "format": FORMAT, "qdd_version": __version__,
        "started_unix": started, "first_row_unix": recorder.t0_unix,
        "clock": "simulated (lockstep)" if lockstep else "monotonic",
        "config": cfg.source, "overrides": list(cfg.overrides), "profile": profile.name,
        "motor_id": cfg.motor.motor_id, "rate_hz": cfg.control.rate_hz,
        "force_n": cfg.control.force_n, "controller": cfg.control.controller,
        "feedback": cfg.control.feedback, "duration_s": duration,
        "state_file": STATE_FILE, "can_log": can_log_name(can_format),
        "events_file": EVENTS_FILE, "events": events.count,
        "rows": recorder.written, "rows_dropped": recorder.dropped,
        "exit_reason": result.reason, "exit_code": result.code,
    })
    _report_end(result)
    click.echo(f"recorded {recorder.written} rows ({recorder.dropped} dropped) and the CAN "
               f"traffic into {out}", err=True)
    sys.exit(result.code)


class _EventFile:
    """The recording's events: each line printed (as ``qdd run`` does) and kept in a file."""

    def __init__(self, path: Path) -> None:
        from ..app.recording import RecordingError

        try:
            self._file = path.open("w", encoding="utf-8")
        except OSError as exc:
            raise RecordingError(f"cannot write: {exc}", source=str(path)) from exc
        self.count = 0

    def say(self, line: str) -> None:
        say(line)
        self._file.write(line + "\n")
        self.count += 1

    def close(self) -> None:
        self._file.close()


@main.command(epilog=EXIT_CODES_HELP)
@click.argument("recording_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--out", "-o", type=click.Path(dir_okay=False),
              help="PNG to write [default: RECORDING_DIR/plot.png].")
def plot(recording_dir: str, out: str | None) -> None:
    """Plot a recording: force (estimated, FT300), setpoint, position, current, phase."""
    from ..app.recording import plot_recording

    rec = Path(recording_dir)
    try:
        written = plot_recording(rec, Path(out) if out else rec / "plot.png")
    except QddError as exc:
        fail(exc)
    click.echo(str(written))


for _command in (status, safe_stop_cmd, can_group, config, profiles, plant, calibrate):
    main.add_command(_command)

if __name__ == "__main__":
    main()
