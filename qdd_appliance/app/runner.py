"""One appliance run, wired from configuration: buses, motor, force source, observers.

:func:`run_session` opens everything a run needs on an :class:`~contextlib.ExitStack`
and closes it in reverse order, the motor always at zero current:

- the host bus and the motor driver;
- the force source: the virtual plant's FT300 model (``sim.enabled``; the plant on a
  second bus of the same channel, in lockstep or in a real-time thread), else the
  FT300 on its serial port, else none (sensorless);
- optional *taps*: python-can listeners (a :class:`can.Logger`, a frame printer) on a
  further bus of the same channel, fed by one :class:`can.Notifier` and drained
  after the run, so the final zero-current frame is always in;
- *observers* (:class:`Observer`): called on the control loop's thread once per tick
  (``on_tick``, must not block) and on the main thread a few times a second and at
  the end (``flush``, may do I/O).

In real time the loop runs on its own thread and the main thread services the
observers and the status display; in lockstep everything runs on the calling thread.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import can

from ..appliance.core import Appliance, ForceSource, Snapshot
from ..clock import Clock, LockstepClock, MonotonicClock
from ..config.app import AppConfig
from ..errors import ConfigError, QddError
from ..hardware.bus import open_bus
from ..hardware.driver import AkMotor
from ..hardware.estop import EstopInput
from ..hardware.tapbus import TappedBus
from ..plant.process import PlantProcess
from ..plant.simulation import make_plant
from ..protocol import CanFrame
from ..protocol.profiles import FirmwareProfile
from ..queues import drain
from ..safety.states import Event, State
from .exitcodes import EXIT_OK, EXIT_TRIPPED, exit_code
from .forcesource import device_force_source
from .rig import appliance_on, wire_centring, wire_centring_to_process
from .rtsched import PLANT_PRIORITY, ensure_realtime, on_cpus, realtime_priority, split_cpus

SERVICE_EVERY_S = 0.2  # the main thread's period for observers and the status display
SERVICE_CHECK_TICKS = 50  # lockstep: how often the loop looks at the wall clock


class Observer(Protocol):
    def attach(self, app: Appliance) -> None: ...

    def on_tick(self, now: float) -> None: ...

    def flush(self) -> None: ...


@dataclass(frozen=True, slots=True)
class RunOptions:
    duration_s: float | None = None
    lockstep: bool = False


@dataclass(slots=True)
class RunResult:
    code: int = EXIT_OK
    reason: str = ""
    phase: str = ""
    last_command: CanFrame | None = None
    last_command_current_a: float | None = None
    app: Appliance | None = field(default=None, repr=False)


class EventLog:
    """An observer that prints the state machine's events (``say``) off the loop's
    thread: the loop only appends them to a queue."""

    def __init__(self, say: Callable[[str], None]) -> None:
        self._say = say
        self._pending: queue.SimpleQueue[Event] = queue.SimpleQueue()

    def attach(self, app: Appliance) -> None:
        app.machine.listeners.append(self._pending.put)

    def on_tick(self, now: float) -> None:
        """Nothing per tick: events arrive through the listener."""

    def flush(self) -> None:
        for ev in drain(self._pending):
            self._say(f"event {ev.line()}")


def check_run_config(cfg: AppConfig, opts: RunOptions) -> None:
    if opts.lockstep and not cfg.sim.enabled:
        raise ConfigError("--lockstep needs the virtual plant (sim.enabled = true)",
                          source=cfg.source, key="sim.enabled")


def run_session(cfg: AppConfig, profile: FirmwareProfile, opts: RunOptions,
                stop: threading.Event, *, observers: Sequence[Observer] = (),
                taps: Sequence[can.Listener] = (),
                show: Callable[[Snapshot], None] | None = None,
                say: Callable[[str], None] = lambda _: None) -> RunResult:
    """Run the appliance until ``stop``, the duration, or a trip. Never raises QddError:
    the result carries the exit code and the reason."""
    result = RunResult()
    motor: AkMotor | None = None
    with ExitStack() as stack:
        stack.callback(_stop_listeners, taps)  # last: after the taps' final drain
        try:
            check_run_config(cfg, opts)
            clock: Clock = LockstepClock() if opts.lockstep else MonotonicClock()
            host_bus, force, cfg, wire = _motor_side(stack, cfg, profile, clock, say)
            tap = None
            if taps:
                tap = TappedBus(host_bus, clock.now)
                stack.callback(tap.shutdown)  # the tap only: the inner bus has its own
                host_bus = tap
                stack.callback(tap.drain, taps)  # the last frames, before the taps stop
                observers = [*observers, _TapDrain(tap, taps)]
            app = appliance_on(cfg, profile, host_bus, clock, force,
                               estop=_estop(stack, cfg, say))
            wire(app)  # the simulated arm to the centring's requests (nothing on a device)
            motor = app.motor
            result.app = app
            if cfg.link.enabled:  # an operator can reset a FAULT: the run may stay up for it
                app.exit_on_fault = not cfg.link.service.hold_fault
                observers = [*observers, _open_link(stack, cfg, say)]
            for obs in observers:
                obs.attach(app)
            result.reason = _drive(app, stop, opts, observers, show, say)
            result.phase = app.phase
            result.code = EXIT_TRIPPED if app.state is State.FAULT else EXIT_OK
        except QddError as exc:
            result.reason, result.code = f"error: {exc}", exit_code(exc)
        finally:
            for obs in observers:
                _flush(obs, result)
    if motor is not None:
        result.last_command = motor.last_command
        result.last_command_current_a = motor.last_command_current_a
    return result


def _flush(obs: Observer, result: RunResult) -> None:
    try:
        obs.flush()
    except QddError as exc:
        if result.code == EXIT_OK:
            result.reason, result.code = f"error: {exc}", exit_code(exc)


def _estop(stack: ExitStack, cfg: AppConfig, say: Callable[[str], None]) -> EstopInput | None:
    """The hardware emergency stop, where ``[estop]`` enables it (the device)."""
    if not cfg.estop.enabled:
        return None
    from ..hardware.estop import GpioEstop  # gpiozero only where a line is read

    try:
        estop = GpioEstop(cfg.estop.gpio)
    except Exception as exc:  # gpiozero's errors: no such line, no GPIO on this host
        raise ConfigError(f"cannot read GPIO {cfg.estop.gpio}: {exc}", key="estop.gpio"
                          ) from exc
    stack.callback(estop.close)
    say(f"emergency stop: GPIO {cfg.estop.gpio} (normally closed to ground)"
        + (", PRESSED" if estop.pressed else ""))
    return estop


def _open_link(stack: ExitStack, cfg: AppConfig, say: Callable[[str], None]) -> Observer:
    """The remote link, closed when the run ends (after the loop's zero current)."""
    from ..config.link import is_local
    from ..link.service import LinkService  # zenoh and pymavlink only when the link is on

    session = cfg.link.session
    if session.insecure and not all(is_local(ep) for ep in session.listen):
        say(f"link: WARNING: link.insecure = true: listening on {', '.join(session.listen)} "
            "without TLS and MAVLink signing; anyone who reaches it can arm the motor")
    service = LinkService(cfg.link.session, cfg.link.service, say=say)
    service.start()
    stack.callback(service.close)
    say(f"link: device {cfg.link.session.device!r} on zenoh "
        f"({cfg.link.session.profile} profile)")
    return service


def open_on(stack: ExitStack, cfg: AppConfig) -> can.BusABC:
    """A bus on the configured channel, shut down when ``stack`` closes."""
    bus = open_bus(cfg.bus)
    stack.callback(bus.shutdown)
    return bus


def _stop_listeners(listeners: Sequence[can.Listener]) -> None:
    for listener in listeners:
        listener.stop()


def make_logger(path: Path) -> can.Listener:
    """A python-can logger; the format follows the suffix (.asc, .blf, .log, .csv)."""
    try:
        logger: can.Listener = can.Logger(str(path))
    except (ValueError, OSError) as exc:
        raise ConfigError(f"cannot write CAN log: {exc}", source=str(path)) from exc
    return logger


Wire = Callable[[Appliance], object]


def _motor_side(stack: ExitStack, cfg: AppConfig, profile: FirmwareProfile, clock: Clock,
                say: Callable[[str], None]) -> tuple[can.BusABC, ForceSource, AppConfig, Wire]:
    """The bus the motor is driven on and the force source: the device's, or the virtual
    plant's (in lockstep on a virtual bus; in real time in its own process, as the motor
    is its own device on the Pi, so the plant's physics never holds the loop's GIL); and
    what wires a virtual plant's arm to the appliance's centring requests."""
    if not cfg.sim.enabled:
        bus = open_on(stack, cfg)
        force, cfg = device_force_source(stack, cfg, clock.now, say=say)
        return bus, force, cfg, lambda app: None
    if isinstance(clock, LockstepClock):
        bus = open_on(stack, cfg)
        plant = make_plant(cfg, open_on(stack, cfg), profile)
        clock.add_hook(plant.advance_to)
        return bus, plant.ft300, cfg, lambda app: wire_centring(app, plant)
    process = stack.enter_context(PlantProcess(cfg, profile))
    split = split_cpus()
    if process.pid is not None:
        if split is not None:
            os.sched_setaffinity(process.pid, split[1])  # off the control loop's CPU
        # below the loop where permitted: a motor is never starved, a plant process can be
        realtime_priority(PLANT_PRIORITY, process.pid)
    return process.bus, process.force, cfg, \
        lambda app: wire_centring_to_process(app, process.arm_requests)


class _TapDrain:
    """An observer that hands the tapped frames to the taps when observers are flushed:
    on the main thread in real time, from the loop's service in lockstep (_Service)."""

    def __init__(self, tap: TappedBus, taps: Sequence[can.Listener]) -> None:
        self._tap, self._taps = tap, taps

    def attach(self, app: Appliance) -> None:
        """Nothing to attach: the tap wraps the motor's bus."""

    def on_tick(self, now: float) -> None:
        """Nothing per tick: the loop only queues frames."""

    def flush(self) -> None:
        self._tap.drain(self._taps)


def _drive(app: Appliance, stop: threading.Event, opts: RunOptions,
           observers: Sequence[Observer], show: Callable[[Snapshot], None] | None,
           say: Callable[[str], None]) -> str:
    on_tick = _combined([o.on_tick for o in observers])
    if opts.lockstep:
        return app.run(stop, duration_s=opts.duration_s,
                       on_tick=_combined([f for f in (on_tick, _Service(app, observers, show))
                                          if f is not None]))
    result: list[str] = []
    errors: list[BaseException] = []
    split = split_cpus()

    def target() -> None:
        try:
            with on_cpus(split[0] if split else None):
                say(f"control loop: {ensure_realtime()}"
                    + (f" on CPU {min(split[0])}" if split else ""))
                result.append(app.run(stop, duration_s=opts.duration_s, on_tick=on_tick))
        except BaseException as exc:  # reported on the main thread
            errors.append(exc)

    worker = threading.Thread(target=target, name="control-loop")
    worker.start()
    try:
        while worker.is_alive():
            worker.join(timeout=SERVICE_EVERY_S)
            for obs in observers:
                obs.flush()
            if show is not None and app.snapshot is not None:
                show(app.snapshot)
    except KeyboardInterrupt:
        stop.set()  # Ctrl-C without a signal handler: end the run at zero current
        worker.join()
    except BaseException:
        stop.set()  # an observer failed on the main thread: end the run, then report
        worker.join()
        raise
    if errors:
        exc = errors[0]
        if isinstance(exc, QddError):
            raise exc
        raise RuntimeError(f"control loop crashed: {exc!r}") from exc
    return result[0] if result else ""


class _Service:
    """Lockstep: the main thread's service (observers' flush, the status line) from the
    loop itself, every SERVICE_EVERY_S of wall time (checked every SERVICE_CHECK_TICKS)."""

    def __init__(self, app: Appliance, observers: Sequence[Observer],
                 show: Callable[[Snapshot], None] | None) -> None:
        self._app, self._observers, self._show = app, observers, show
        self._ticks = 0
        self._next = time.monotonic() + SERVICE_EVERY_S

    def __call__(self, now: float) -> None:
        self._ticks += 1
        if self._ticks < SERVICE_CHECK_TICKS:
            return
        self._ticks = 0
        if time.monotonic() < self._next:
            return
        self._next = time.monotonic() + SERVICE_EVERY_S
        for obs in self._observers:
            obs.flush()
        if self._show is not None and self._app.snapshot is not None:
            self._show(self._app.snapshot)


def _combined(calls: list[Callable[[float], None]]) -> Callable[[float], None] | None:
    if not calls:
        return None
    if len(calls) == 1:
        return calls[0]

    def on_tick(now: float) -> None:
        for call in calls:
            call(now)

    return on_tick


__all__ = ["EventLog", "Observer", "RunOptions", "RunResult", "check_run_config",
           "make_logger", "open_on", "run_session"]
