"""The ``qdd`` command line: parse, build objects, call. Only the entry point imports it.

Every command that reads a configuration takes the same two options: ``--config``
and ``--set section.key=value`` (repeatable); ``QDD_<SECTION>_<KEY>`` variables sit
between the two. The logic lives in the modules each command calls.
"""

from __future__ import annotations

import functools
import importlib
import json
import struct
import sys
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can
import click
from can.io.blf import BLFParseError

from .. import __version__
from ..app.exitcodes import EXIT_CONFIG
from ..config.app import AppConfig, collect_config
from ..config.layered import Override
from ..errors import ConfigError, QddError
from ..hardware.candump import DumpPrinter, dump_bus
from ..protocol.profiles import available_profiles, load_profile
from .common import (
    EXIT_CODES_HELP,
    config_options,
    fail,
    load,
    say,
    stop_on_signals,
)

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
        "format": "qdd-recording/1", "qdd_version": __version__,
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


# --- the motor and the bus -------------------------------------------------------------


@main.command(epilog=EXIT_CODES_HELP)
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


@main.command("safe-stop", epilog=f"{EXIT_CODES_HELP} 7 (safe-stop): the zero frames went "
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


@main.group("can")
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


# --- configuration, profiles, plant ----------------------------------------------------


@main.group()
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


@main.group()
def profiles() -> None:
    """Firmware profiles."""


@profiles.command("list")
def profiles_list() -> None:
    """List the firmware profiles found."""
    for name in available_profiles():
        p = load_profile(name)
        click.echo(f"{name:<24} {p.motor_model:<8} {p.family:<7} {p.description}")


@main.group()
def plant() -> None:
    """The virtual plant."""


@plant.command("characterize")
@config_options
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def plant_characterize(config_path: str, sets: tuple[str, ...], as_json: bool) -> None:
    """Measure backdrive force, static force per amp and belt-mode frequency."""
    from ..calibration import characterize as ch

    cfg, profile = load(config_path, sets)
    # characterize() step by step, with progress on stderr (the whole takes minutes)
    steps = (("backdrive force", ch.backdrive_force), ("static force per amp", ch.force_per_amp),
             ("belt mode", ch.belt_mode), ("friction sweep", ch.friction_sweep))
    out: dict[str, Any] = {"profile": profile.name}
    try:
        for i, (label, step) in enumerate(steps, 1):
            started = time.monotonic()
            say(f"plant characterize: {i}/{len(steps)} {label} ...")
            out.update(step(cfg, profile))
            say(f"plant characterize: {i}/{len(steps)} {label}: "
                f"{time.monotonic() - started:.1f} s")
    except QddError as exc:
        fail(exc)
    result = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            click.echo(f"{k:<36} {v}")


@main.group()
def calibrate() -> None:
    """Measure this device through its motor (at the bench, with the appliance stopped)."""


@calibrate.command("friction", epilog=EXIT_CODES_HELP)
@config_options
@click.option("--probe-free", is_flag=True,
              help="Confirm that nothing touches the probe (no patient, phantom or hand): "
                   "the sweep moves it along its travel. Required.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def calibrate_friction(config_path: str, sets: tuple[str, ...], probe_free: bool,
                       as_json: bool) -> None:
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
    cfg, result = _calibration(friction_from_config, config_path, sets)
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
@click.option("--probe-blocked", is_flag=True,
              help="Confirm that the probe rests on a rigid stop (a block on the bench, "
                   "never a person) with the FT300 reading it. Required.")
@click.option("--hold", "hold_s", type=click.FloatRange(1.0, 20.0), default=3.0,
              show_default=True, help="Seconds at each step (longer: a noisier FT300 "
                                      "averages out; the last two thirds count).")
@click.option("--json", "as_json", is_flag=True, help="One JSON object on stdout.")
def calibrate_force_per_amp(config_path: str, sets: tuple[str, ...], probe_blocked: bool,
                            hold_s: float, as_json: bool) -> None:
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
                             config_path, sets)
    if _print_result(result, as_json):
        return
    click.echo(f"\nforce per amp is {result['force_per_amp_error_pct']:+.1f} % against the "
               "model's N K_t / r")
    click.echo(f"in the config:\n[model]\ntorque_constant_nm_per_a = "
               f"{result['torque_constant_nm_per_a']:.4f}  # qdd calibrate force-per-amp")


def _calibration(run: Callable[..., dict[str, Any]], config_path: str, sets: Sequence[str]
                 ) -> tuple[AppConfig, dict[str, Any]]:
    """Load, run with Ctrl-C and SIGTERM as its stop, or exit with the error's code."""
    cfg, profile = load(config_path, sets)
    stop = stop_on_signals()
    where = "an in-process virtual plant" if cfg.sim.enabled else (
        f"{cfg.bus.interface}:{cfg.bus.channel}")
    say(f"calibrating motor {cfg.motor.motor_id} on {where}; Ctrl-C stops it at zero current")
    try:
        return cfg, run(cfg, profile, stop=stop.is_set)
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


if __name__ == "__main__":
    main()
