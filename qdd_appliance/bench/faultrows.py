"""The fault-injection matrix's rows: what each injects, the state and fault it must end
in, and its detection bound (docs/safety.md, "The fault matrix"). :mod:`.faults` runs them."""

from __future__ import annotations

import math
import os
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from ..appliance.core import Appliance
from ..clock import LockstepClock
from ..config.app import AppConfig
from ..control.base import ForceController
from ..estimation.kalman import Estimate
from ..hardware.bus import BusConfig, open_bus
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile
from ..safety.faults import Fault
from ..safety.limits import SafetyConfig
from ..safety.states import State
from .canfuzz import FUZZ_FRAMES, FUZZ_PER_TICK, CanFuzzer

SURFACE_M = 0.008  # the resting surface, close to the probe: contact in about a second
#: what a garbage status on the motor's own id may trip (any of them)
STATUS_LIES = (Fault.MOTOR_ERROR | Fault.TRAVEL | Fault.OVER_TEMP | Fault.VELOCITY
               | Fault.FORCE_LIMIT | Fault.FORCE_RATE | Fault.ESTIMATOR | Fault.FT_DISAGREE
               | Fault.STATUS_FROZEN)


@dataclass(slots=True)
class Rig:
    """One row's running appliance and plant (what an injection may touch)."""

    cfg: AppConfig
    app: Appliance
    plant: VirtualPlant
    clock: LockstepClock
    stop: threading.Event
    t_inject: float = math.nan
    state_at_end: State | None = None  # before the run's own stop fade-out
    detectable_at: float = math.nan  # when the fault became detectable (default: inject)
    stalls: int = 0
    bus_cfg: BusConfig | None = None  # the row's bus (a third node may join it)
    fuzz: CanFuzzer | None = None
    plant_tx0: int = 0  # the plant's replies sent when the fuzz began
    mark: float = math.nan  # a row's own moment (findingrows.py: when it reset)
    stalls_done: bool = False
    refused: list[str] = field(default_factory=list)  # parameter sets the appliance refused
    why: list[str] = field(default_factory=list)  # a row's own findings, for the verdict


Inject = Callable[[Rig], None]


@dataclass(frozen=True, slots=True)
class Row:
    name: str
    inject: Inject
    state: State  # the state the appliance must be in at the end
    fault: Fault = Fault.NONE  # the flag that must be latched (NONE: no trip allowed)
    bound_periods: float | None = None  # detection bound; None: not timed
    after_s: float = 1.0  # run this long after the injection
    motion: Literal["none", "sudden"] = "none"
    surface_m: float = SURFACE_M
    watch: Callable[[Rig, float], None] | None = None  # per tick, after injection
    kind: Literal["loop", "kill", "config", "boot"] = "loop"
    note: str = ""
    #: also passes if the appliance still holds contact at the end with nothing latched
    #: (a fault whose detection is indirect: safe either way, the force checks still hold)
    holds_too: bool = False


# --- injections ---------------------------------------------------------------------


def _hook(**values: Any) -> Inject:
    def inject(rig: Rig) -> None:
        for k, v in values.items():
            setattr(rig.plant.faults, k, v)

    return inject


def runaway(rig: Rig) -> None:
    rig.app.controller = _Runaway(rig.app.controller)


class _Runaway:
    """A controller bug: full current from now on."""

    name = "runaway"

    def __init__(self, inner: ForceController) -> None:
        self.inner = inner

    def start(self, output_a: float, setpoint_n: float, est: Estimate) -> None:
        self.inner.start(output_a, setpoint_n, est)

    def step(self, setpoint_n: float, est: Estimate, dt: float) -> float:
        return 6.0


def _bus_loss(rig: Rig) -> None:
    rig.app.motor.bus.shutdown()


def _link_loss(rig: Rig) -> None:
    rig.app.link_ok = False


def _estop(rig: Rig) -> None:
    rig.app.submit("estop")


def _sigterm(rig: Rig) -> None:
    """A real SIGTERM to this process, taken by a handler that does what the CLI's does
    (``stop_on_signals``: set the loop's stop event). Python runs it on the main
    thread: the wait returns once it has."""
    old = signal.signal(signal.SIGTERM, lambda _sig, _frame: rig.stop.set())
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        if not rig.stop.wait(1.0):
            rig.why.append("the SIGTERM handler did not run")
    finally:
        signal.signal(signal.SIGTERM, old)


def _stall(rig: Rig, now: float) -> None:
    """30 ms stalls (a swapping host, a blocked thread) every 0.1 s; detectable once the
    deadlines they cost pass the burst limit."""
    stats = rig.app.last_loop_stats
    if math.isnan(rig.detectable_at) and stats is not None and (
            stats.missed > rig.cfg.safety.deadline_burst):
        rig.detectable_at = now
    if rig.stalls < 5 and now >= rig.t_inject + 0.1 * rig.stalls:
        rig.stalls += 1
        rig.clock.advance(0.030)


def _heat_watch(rig: Rig, now: float) -> None:
    # the status carries whole degrees: the trip value shows from half a degree below
    trip = rig.cfg.safety.temp_trip_c - 0.5
    if math.isnan(rig.detectable_at) and rig.plant.state.board_c >= trip:
        rig.detectable_at = now


def _stuck(rig: Rig) -> None:
    rig.app.controller = _Stuck(rig.app.controller, 1.0)


class _Stuck:
    """A controller bug: its output stuck at one value (a stale register, a wrong
    scale): nothing exceeds a limit, the force is simply not the one asked for."""

    name = "stuck"

    def __init__(self, inner: ForceController, amps: float) -> None:
        self.inner, self.amps = inner, amps

    def start(self, output_a: float, setpoint_n: float, est: Estimate) -> None:
        self.inner.start(output_a, setpoint_n, est)

    def step(self, setpoint_n: float, est: Estimate, dt: float) -> float:
        return self.amps


def _off_track_watch(rig: Rig, now: float) -> None:
    """Detectable once the true contact force has left the tracking band."""
    if math.isnan(rig.detectable_at) and abs(
            rig.plant.state.contact_n - rig.app.setpoint_n) > rig.cfg.safety.force_tracking_n:
        rig.detectable_at = now


def _fuzz_start(rig: Rig) -> None:
    """A third node joins the bus (see canfuzz.py); its frames go from the next tick."""
    assert rig.bus_cfg is not None
    rig.fuzz = CanFuzzer(open_bus(rig.bus_cfg), rig.app.motor, seed=FUZZ_FRAMES)
    rig.plant_tx0 = rig.plant.firmware.counters.tx
    rig.app.exit_on_fault = False  # the loop keeps running (and counting) in FAULT


def _fuzz_tick(rig: Rig, now: float) -> None:
    """Per tick: what the last burst and the plant's replies put on the bus must all have
    been counted by the driver's drain (lockstep: they arrived before this tick's poll;
    none is counted twice), then the next burst."""
    fz = rig.fuzz
    if fz is None:
        return
    missing = fz.uncounted(rig.plant.firmware.counters.tx - rig.plant_tx0)
    if missing and not rig.why:
        rig.why.append(f"{missing} frames not counted by the driver at t={now:.3f} s")
    if fz.done:
        fz.bus.shutdown()
        rig.fuzz = None
        return
    fz.burst()


def _hardware_estop(rig: Rig) -> None:
    """The e-stop's contact opens (pressed) on a GPIO line of gpiozero's mock factory."""
    from gpiozero.pins.mock import MockFactory

    from ..hardware.estop import GpioEstop

    factory = MockFactory()
    line = GpioEstop(17, pin_factory=factory)
    factory.pin(17).drive_low()  # wired and closed: not pressed
    rig.app.estop_input = line
    factory.pin(17).drive_high()  # pressed


def _nothing(rig: Rig) -> None:
    """The fault is in the motion profile or the clock, not a hook."""


def rows(cfg: AppConfig, profile: FirmwareProfile) -> list[Row]:
    """The matrix, in its order: the bus, the motor's error codes, the sensors, then the
    procedures (stops, kills, bad configurations)."""
    s, rate = cfg.safety, cfg.control.rate_hz
    motor = [Row(f"motor-error-{code}", _hook(error_code=code), State.FAULT, Fault.MOTOR_ERROR,
                 3, note=name) for code, name in sorted(profile.error_codes.items()) if code]
    from .findingrows import finding_rows

    return [*_bus_rows(s, rate), *motor, *_sensor_rows(s, rate),
            *_procedure_rows(s, rate, profile), *finding_rows(s, rate)]


def _bus_rows(s: SafetyConfig, rate: float) -> list[Row]:
    return [
        Row("can-silence", _hook(silent=True), State.FAULT, Fault.STATUS_TIMEOUT,
            s.status_timeout_periods + 2),
        Row("frame-loss-1pct", _hook(drop_rx_fraction=0.01, drop_tx_fraction=0.01),
            State.IN_CONTACT, after_s=2.0, note="tolerated"),
        Row("frame-loss-10pct", _hook(drop_rx_fraction=0.10, drop_tx_fraction=0.10),
            State.IN_CONTACT, after_s=2.0, note="tolerated"),
        Row("reply-delay-1ms", _hook(reply_delay_s=0.001), State.IN_CONTACT, note="tolerated"),
        # query-reply statuses 5 ms late: one a tick all the same, so no count shows it;
        # the estimates part (FT_DISAGREE, FORCE_LIMIT's predicted stop, VELOCITY) on
        # seeds 2-5 within 0.2-0.3 s, while on seed 1 the loop holds 5 N through 3 s
        # (peak 5.74 N): which one depends on the last bits of the filter's arithmetic
        # (docs/safety.md, "reply-delay-5ms")
        Row("reply-delay-5ms", _hook(reply_delay_s=0.005), State.FAULT,
            Fault.FT_DISAGREE | Fault.FORCE_LIMIT | Fault.VELOCITY, after_s=2.0,
            holds_too=True, note="the estimates part and it trips, or it holds: safe"),
        Row("reply-delay-100ms", _hook(reply_delay_s=0.100), State.FAULT, Fault.STATUS_TIMEOUT,
            s.status_timeout_periods + 2),
        Row("can-fuzz-100k", _fuzz_start, State.FAULT, STATUS_LIES,
            after_s=FUZZ_FRAMES / FUZZ_PER_TICK / rate + 0.05, watch=_fuzz_tick,
            note=f"{FUZZ_FRAMES:,} random and mutated frames, the status id's among them: "
                 "a lying status trips; then zero current, every frame counted"),
        Row("frozen-status", _hook(freeze_status=True), State.FAULT, Fault.STATUS_FROZEN,
            s.frozen_status_s * rate + 3),
        Row("bus-loss", _bus_loss, State.FAULT, Fault.BUS_ERROR, s.bus_error_limit + 1,
            after_s=1.2, note="the motor's own command timeout zeroes it"),
    ]


def _sensor_rows(s: SafetyConfig, rate: float) -> list[Row]:
    ft_bound = (s.ft_dropout_s + 0.022) * rate + 2  # + sample spacing and latency
    return [
        Row("over-temperature-ramp", _hook(board_heat_c_per_s=25.0), State.FAULT,
            Fault.OVER_TEMP, 3, after_s=3.0, watch=_heat_watch, note="derates first"),
        Row("encoder-glitch", _hook(encoder_glitch_frames=1), State.IN_CONTACT,
            note="one wild frame is dropped"),
        Row("encoder-glitch-burst", _hook(encoder_glitch_frames=8), State.FAULT, Fault.TRAVEL,
            s.encoder_glitch_limit + 2),
        Row("ft300-dropout", _hook(ft_dropout=True), State.FAULT, Fault.FT_DROPOUT, ft_bound,
            note="release ramp, then FAULT"),
        Row("ft300-spike", _hook(ft_spike_n=30.0, ft_spike_samples=1), State.IN_CONTACT,
            note="one sample is not a trip"),
        Row("ft300-spike-burst", _hook(ft_spike_n=30.0, ft_spike_samples=4), State.FAULT,
            Fault.FORCE_LIMIT, 0.032 * rate + 2),
        Row("ft300-nan", _hook(ft_nan_samples=5), State.IN_CONTACT, note="50 ms of NaN"),
        Row("ft300-nan-long", _hook(ft_nan_samples=40), State.FAULT, Fault.FT_DROPOUT,
            ft_bound),
        Row("ft300-reads-zero", _hook(ft_gain=0.0), State.FAULT, Fault.FT_DISAGREE,
            after_s=2.0, note="a dead sensor streaming zeros"),
    ]


def _procedure_rows(s: SafetyConfig, rate: float, profile: FirmwareProfile) -> list[Row]:
    return [
        Row("sudden-tissue-motion", _nothing, State.IN_CONTACT, motion="sudden", after_s=2.0,
            surface_m=0.020,
            note="paper: 20 mm in 0.25 s"),
        Row("runaway-controller", runaway, State.FAULT, Fault.FORCE_LIMIT | Fault.FT_DISAGREE,
            note="full current: implausible push or the stopping bound"),
        Row("controller-stuck", _stuck, State.FAULT, Fault.FORCE_TRACKING,
            (s.force_tracking_s + 0.15) * rate, after_s=s.force_tracking_s + 2.0,
            watch=_off_track_watch,
            note="its output stuck at 1 A: 8.5 N for 5 asked, under every limit; released"),
        Row("missed-deadlines", _nothing, State.FAULT, Fault.DEADLINES, 2, watch=_stall),
        Row("link-loss", _link_loss, State.STANDBY, bound_periods=2,
            note=f"policy {s.link_loss_policy}"),
        Row("emergency-stop", _estop, State.FAULT, Fault.ESTOP, 2),
        Row("hardware-estop", _hardware_estop, State.FAULT, Fault.ESTOP, 1,
            note="GPIO line (mock pins): zero current in the next period"),
        Row("sigterm", _sigterm, State.STANDBY, bound_periods=s.stop_fade_s * rate + 2,
            note="fade-out, then zero"),
        Row("sigkill-then-safe-stop", _nothing, State.IN_CONTACT, kind="kill",
            bound_periods=0.040 * rate, note="ExecStopPost's qdd safe-stop"),
        Row("sigkill-no-safe-stop", _nothing, State.IN_CONTACT, kind="kill",
            bound_periods=(profile.command_timeout_ms / 1000 + 0.01) * rate,
            note="the motor's own command timeout"),
        Row("bad-config-force-ceiling", _nothing, State.BOOT, kind="config",
            note="safety.force_limit_n=25"),
        Row("bad-config-travel", _nothing, State.BOOT, kind="config",
            note="safety.travel_max_m=0.06"),
    ]


__all__ = ["SURFACE_M", "Inject", "Rig", "Row", "rows", "runaway"]
