"""The appliance: built from its configuration, booted (the self-test and the rate
choice), then run by its loop until stopped, the duration, or a fault; every exit at
zero current. A stop request (SIGTERM, Ctrl-C, the duration) fades an energised motor
out over ``safety.stop_fade_s`` with the interlocks still watching, then sends zero.

Where the rest lives: one tick in tick.py, the approach and the release in motion.py,
the operator's commands and parameters in commands.py, the records it reads and shows
in records.py, the scheduler in loop.py, the rate choice in ratechoice.py.
"""

from __future__ import annotations

import gc
import math
import queue
import sys
import threading
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from time import perf_counter

from ..clock import Clock
from ..config.app import AppConfig
from ..control.base import ForceController
from ..control.dither import Dither
from ..control.forceprofile import ForceProfile
from ..errors import BusError, EncodeError
from ..estimation.kalman import Estimate, ForceEstimator
from ..estimation.ktcheck import KtCheck
from ..estimation.model import NominalModel
from ..estimation.twin import SensorlessTwin, twin_every
from ..hardware.driver import AkMotor
from ..hardware.estop import EstopInput
from ..hardware.forcesample import ForceSample
from ..safety.faults import Fault, Trip
from ..safety.machine import SafetyMachine
from ..safety.record import TickRecord
from ..safety.states import ENERGISED, State
from .centring import CentringWatch
from .commands import Reply
from .ktwatch import KtBands, KtWatch
from .loop import SPIN_SHARE, DeadlineScheduler, LoopStats
from .profileplayer import ProfilePlayer
from .ratechoice import PathTimer, RateChoice, choose_rate, time_control_path
from .records import ForceSource, NoForceSensor, Snapshot
from .selftest import self_test
from .tick import TRACK_TICKS, Tick
from .wiring import (
    build_controller,
    build_estimator,
    build_interlocks,
    fused_feedback,
    nominal_model,
)

AUTO_ARM_WAIT_S = 2.0  # control.auto_arm: arm as soon as the checks allow, within this
GC_EVERY_TICKS = 1000
MAX_DT_S = 0.1  # beyond this the loop is not running: the status timeout trips first

COMPUTE_RING = 1024  # ticks of compute time kept for the link's loop statistics
#: the sections of a tick, timed in :attr:`Appliance.marks` (qdd bench loop reports them)
TICK_SECTIONS = ("estimator", "interlocks", "controller", "driver", "deferred", "observers")


class Appliance(Tick):
    def __init__(self, cfg: AppConfig, motor: AkMotor, force: ForceSource, clock: Clock, *,
                 controller: ForceController | None = None,
                 estimator: ForceEstimator | None = None,
                 model: NominalModel | None = None,
                 path_timer: PathTimer | None = None,
                 estop: EstopInput | None = None) -> None:
        """``estop``: the hardware emergency stop (hardware/estop.py), read every tick."""
        self.cfg = cfg
        self.estop_input = estop
        self.motor = motor
        self.force_source = force
        self.clock = clock
        self.model = model or nominal_model(cfg, motor.profile)
        self.estimator = estimator or build_estimator(cfg, self.model, motor.profile)
        self.controller = controller or build_controller(cfg, self.model)
        self.machine = SafetyMachine()
        self.fused = fused_feedback(cfg)
        self.interlocks = build_interlocks(cfg, self.model, motor.profile)
        self.setpoint_n = cfg.control.force_n
        self._safety_at_start = cfg.safety  # what a run-time loosening is measured against
        self.exit_reason = ""
        self.exit_on_fault = True  # the CLI's runs end in FAULT; a linked service stays
        #: fed by the link (issue 5) through :attr:`link_ok`; watched while energised
        self._link_ok, self.link_drops = True, 0
        self.snapshot: Snapshot | None = None
        self.record: TickRecord | None = None  # the last tick's (safety/record.py)
        self.estimate: Estimate | None = None
        self.last_loop_stats: LoopStats | None = None
        self._commands: queue.SimpleQueue[tuple[str, float, Reply | None]] = queue.SimpleQueue()
        self._profiles: queue.SimpleQueue[tuple[ForceProfile | None, Reply | None]] = \
            queue.SimpleQueue()
        self.force_profile: ProfilePlayer | None = None  # a force profile playing
        self._retarget_n = cfg.control.force_n
        self.rate_choice: RateChoice | None = None  # set at boot
        #: times the control path for the rate choice (None: ratechoice's, real time only)
        self.path_timer = path_timer
        self._init_shadow()
        self._init_tick_state()
        self._init_limits()
        self._params = self._param_table()
        #: perf_counter marks of the last tick's sections (TICK_SECTIONS), for profiling
        self.marks = [0.0] * (len(TICK_SECTIONS) + 1)
        #: the compute time (s) of the last COMPUTE_RING ticks (tick start to the end of the
        #: deferred work), one store a tick, read as percentiles by the link's thread
        self.compute_ring = array("d", [math.nan]) * COMPUTE_RING
        self._ring_i = 0
        #: travel centring (appliance/centring.py; None: ``[centring] enabled`` is false)
        self.centring = (CentringWatch(cfg.centring, cfg.control.rate_hz)
                         if cfg.centring.enabled else None)

    def _init_shadow(self) -> None:
        """Fused: a sensorless twin of the estimator, so the FT300 can be doubted (being
        sensorless, it keeps the force's slow random walk at every speed: see
        ForceEstimator._regime)."""
        cfg, est = self.cfg, self.estimator
        self._shadow_every = twin_every(cfg.control.rate_hz)
        self._shadow = (SensorlessTwin(self.model, est.belt, est.tuning)
                        if cfg.control.feedback == "fused" else None)
        self._shadow_force = math.nan
        self._shadow_q = self._shadow_t = 0.0  # current x time, and time, since its step
        self._shadow_n = 0
        self._twin_in: tuple[float, bool, bool, float, float] | None = None
        #: fused, with [model] kt_check: the force-per-amp check (ktwatch.py); not for the
        #: paper's PID, which is the published controller and believes no model
        self.kt_watch = (KtWatch(KtCheck(self.model), KtBands.of(cfg.model))
                         if self._shadow is not None and cfg.model.kt_check
                         and cfg.control.controller != "paper" else None)
        self._kt_scale = 1.0  # model amps per motor amp (KtWatch.scale)
        self._ft_new: list[ForceSample] = []  # this tick's FT300 samples (for the check)

    def _init_tick_state(self) -> None:
        """What the ticks carry from one to the next."""
        self._touch_time = 0.0
        self._last_two_ft = [-math.inf, -math.inf]
        self._last_ft_time = -math.inf
        self._ft_ref = (-math.inf, 0.0)  # the last FT300 sample, and the probe's place then
        self._track: deque[tuple[float, float]] = deque(maxlen=TRACK_TICKS)  # (t, x)
        self._speed_ref = 0.0
        self._speed_int = 0.0
        self._r = self.cfg.geometry.pulley_radius_m
        self._sent = [0.0, 0.0]  # currents sent one and two ticks ago
        self._x = 0.0  # belt position from the last plausible status (m): the encoder
        self._v = 0.0  # its velocity (m/s at the belt)
        #   (the probe is the belt less its stretch, F / k_belt: the estimator's position)
        self._new_status = False
        self._force_prev = math.nan
        self._force_rate = 0.0
        self._controlling = False  # the force controller has been started
        self._release_from_n = 0.0
        self._fault_from_a = 0.0
        self._fade_from_a: float | None = None  # set while a stop request fades out
        self._link_handled = False
        self._drops_seen = 0  # the link drops the tick has acted on
        self._auto_arm_until = -math.inf  # auto-arm keeps trying until then
        self._arm_refused = ""
        self._missed = 0

    @property
    def link_ok(self) -> bool:
        """The remote link is ok (the link service writes it). Every False written is
        counted in :attr:`link_drops`, so the tick acts on a loss even when the link was
        back before its next look (a link service closed and another attached between
        two ticks: the restart is a link loss)."""
        return self._link_ok

    @link_ok.setter
    def link_ok(self, ok: bool) -> None:
        if not ok:
            self.link_drops += 1
        self._link_ok = ok

    def _init_limits(self) -> None:
        cfg, profile = self.cfg, self.motor.profile
        self._max_a = min(cfg.control.max_current_a, profile.current_limit_a)
        # the damping headroom beyond max_current_a only with the FT300 watching: sensorless,
        # the headroom and the surface feed-forward ran the probe into the speed interlock
        # in the sudden movement (docs/benchmarks.md)
        self._peak_a = (min(max(cfg.control.transient_current_a, self._max_a),
                            profile.current_limit_a) if self.fused else self._max_a)
        c = cfg.control
        # sensorless: keep the gearbox sliding, so its friction is known (control/dither.py)
        self._dither = Dither(c.sensorless_dither_a if not self.fused else 0.0,
                              c.sensorless_dither_hz)

    # --- reading ------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self.machine.state

    @property
    def sent_a(self) -> float:
        """The current last sent to the motor (A)."""
        return self._sent[0]

    @property
    def phase(self) -> str:
        return self.machine.state.name.lower()

    # --- commands (any thread): commands.py -------------------------------------

    # --- the loop -----------------------------------------------------------------

    def boot(self) -> None:
        """BOOT: the self-test and the choice of rate (ratechoice.py), then STANDBY (or
        FAULT naming what failed)."""
        choice = self._choose_rate()  # first: the self-test's status must be fresh after it
        period = 1.0 / (choice.rate_hz or self.cfg.control.rate_hz)
        self.rate_choice = choice
        if choice.rate_hz is not None:  # before the self-test too: the filters' matrices
            self._apply_rate(choice.rate_hz)  # take 0.4-0.7 s at 100-250 Hz on a loaded
            # host, which after it aged the last status past its timeout at the first tick
        problem = self_test(self.motor, self.clock, self.cfg.safety, period_s=period)
        if problem is None and choice.rate_hz is None:
            problem = choice.reason
        now = self.clock.now()
        self.machine.booted(now, problem, detail=f"rate {choice.reason}")
        self.interlocks.reset(now)
        st = self.motor.last_status
        if st is not None:
            self._x = st.position_rad * self._r
            self.interlocks.encoder_plausible(self._x)
        self._restart_estimators(now)  # the first status initialises them
        if self.cfg.control.auto_arm and self.machine.state is State.STANDBY:
            self._auto_arm_until = now + AUTO_ARM_WAIT_S

    def _choose_rate(self) -> RateChoice:
        """The highest configured rate this host's control path holds (in lockstep: the
        highest, untimed)."""
        timer = self.path_timer
        if timer is None and self.clock.simulated:
            return choose_rate(self.cfg, None)
        time_path = timer or time_control_path
        cfg, profile, model = self.cfg, self.motor.profile, self.model
        return choose_rate(cfg, lambda period_s: time_path(cfg, profile, model, period_s))

    def _apply_rate(self, rate_hz: float) -> None:
        """Run at ``rate_hz``: the twin's decimation, the interlocks' burst, the filter's
        matrices (computed now, not in the loop; in simulated time, where no tick has a
        deadline, each as it is first used: a lockstep step is always one period, so a
        run needs a few of the ~200 a real-time loop keeps ready)."""
        self.cfg = replace(self.cfg, control=replace(self.cfg.control, rate_hz=rate_hz))
        self._shadow_every = twin_every(rate_hz)
        self.interlocks.set_rate(rate_hz)
        ahead = not self.clock.simulated
        if ahead:
            self.estimator.prepare(1.0 / rate_hz)
        self.estimator.split_phase(1.0 / rate_hz)
        if self._shadow is not None and ahead:
            self._shadow.prepare(1.0 / rate_hz)
        if self.centring is not None:
            self.centring.set_rate(rate_hz)

    def run(self, stop: threading.Event, *, duration_s: float | None = None,
            on_tick: Callable[[float], None] | None = None) -> str:
        """BOOT, then run until ``stop`` is set, the duration passes, or (with
        :attr:`exit_on_fault`) a fault; zero current at exit, whatever the exit."""
        # The garbage collector: everything built so far is frozen out of its reach, and it
        # does not run inside the loop; gen-0 is collected by hand once a second, at the
        # end of a tick, where a pause costs slack and not a deadline.
        gc_was_enabled = gc.isenabled()
        gc.freeze()
        gc.disable()
        # Another thread that holds the GIL when the loop wakes keeps it for up to the
        # switch interval (5 ms by default): in real time, at most half a period.
        switch = sys.getswitchinterval()
        if not self.clock.simulated:
            sys.setswitchinterval(min(switch, 0.5 / self.cfg.control.rate_hz))
        try:
            self.boot()  # the duration counts from here: timing the host takes a moment
            t_end = self.clock.now() + duration_s if duration_s is not None else math.inf
            self._loop(stop, t_end, on_tick)
        except BaseException as exc:
            if self.machine.state is not State.FAULT:
                self._trip(Trip(Fault.SOFTWARE, f"loop stopped by {exc!r}"), self.clock.now())
            self.exit_reason = self.exit_reason or f"error: {exc}"
            raise
        finally:
            self.motor.safe_zero()
            sys.setswitchinterval(switch)
            gc.unfreeze()
            if gc_was_enabled:
                gc.enable()
        return self.exit_reason

    def _loop(self, stop: threading.Event, t_end: float,
              on_tick: Callable[[float], None] | None) -> None:
        sched = DeadlineScheduler(self.clock, self.cfg.control.rate_hz, spin_share=SPIN_SHARE)
        self.last_loop_stats = sched.stats
        period = sched.period
        prev = self.clock.now()
        m = self.machine
        marks = self.marks
        while True:
            now = sched.wait()
            marks[0] = perf_counter()
            self._missed = sched.stats.missed
            if self._fade_from_a is None and (stop.is_set() or now >= t_end):
                why = "stopped by operator" if stop.is_set() else "duration reached"
                self.exit_reason = self.exit_reason or why
                if not self._begin_fade(now, why):
                    return
            # the time that really passed (a stall must not be filtered as 1 ms)
            dt = min(max(now - prev, 0.5 * period), MAX_DT_S)
            prev = now
            amps = self.cycle(now, dt)
            self.compute_ring[self._ring_i] = marks[5] - marks[0]
            self._ring_i = (self._ring_i + 1) % COMPUTE_RING
            self._snap(now, amps, sched)
            if self.centring is not None and self.estimate is not None:
                self.centring.step(now, self.estimate.position_m,
                                   m.state is State.IN_CONTACT)
            if on_tick is not None:
                on_tick(now)
            marks[6] = perf_counter()
            if self._fade_from_a is not None and m.state is not State.RELEASING:
                return  # the fade is over (or a trip ended it)
            if (self._fade_from_a is not None and m.pending is None
                    and now - m.since >= self.cfg.safety.stop_fade_s):
                m.released(now, f"{self.exit_reason}: faded out")
                return
            if m.state is State.FAULT and self.exit_on_fault:
                self.exit_reason = m.fault_cause
                return
            if sched.stats.ticks % GC_EVERY_TICKS == 0:
                gc.collect(0)

    def cycle(self, now: float, dt: float) -> float:
        """One period without the scheduler: the tick, its command on the bus, then the
        deferred work (:meth:`_after_send`); returns the current sent. The loop runs this;
        so does anything that drives the appliance tick by tick (the fault matrix)."""
        marks = self.marks
        amps = self.tick(now, dt)
        self._send(now, amps)
        marks[4] = perf_counter()
        self._after_send()
        marks[5] = perf_counter()
        return amps

    def _begin_fade(self, now: float, why: str) -> bool:
        """Start the stop fade-out; False when nothing is energised (stop at once)."""
        m = self.machine
        if m.state not in ENERGISED:
            return False
        self._fade_from_a = self._sent[0]
        self._controlling = False
        if m.pending is not None:
            return True  # a fault is ramping down already: it finishes, then FAULT
        if m.state is not State.RELEASING:
            m.begin_release(now, f"{why}: fade-out")
        else:
            m.since = now
        return True

    def _send(self, now: float, amps: float) -> None:
        try:
            self.motor.command_current(amps)
        except BusError:
            self.interlocks.bus_result(False)
            amps = 0.0
        except EncodeError as exc:  # the driver has sent zero already
            self._trip(Trip(Fault.SOFTWARE, str(exc)), now)
            amps = 0.0
        else:
            self.interlocks.bus_result(True)
        self._sent = [amps, self._sent[0]]

    def _snap(self, now: float, amps: float, sched: DeadlineScheduler) -> None:
        """Observe: the snapshot of the tick's record and what was sent (records.py)."""
        rec, stats = self.record, sched.stats
        st = self.motor.last_status
        est = rec.estimate if rec is not None else None
        self.snapshot = Snapshot(
            now, self.machine.state.name, est.force_n if est else 0.0,
            est.measured_force_n if est else math.nan, self.setpoint_n,
            est.position_m * 1000.0 if est else self._x * 1000.0, amps,
            st.temperature_c if st else math.nan, stats.rate_hz, stats.missed,
            self.machine.faults.value | self.interlocks.warnings.value,
            self.cfg.control.rate_hz, rec, self.interlocks.active_limit)


__all__ = ["COMPUTE_RING", "TICK_SECTIONS", "Appliance", "ForceSource", "NoForceSensor",
           "Reply", "Snapshot"]
