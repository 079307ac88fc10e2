"""The appliance's control loop: the state machine, the interlocks and the controller,
one tick at a time; every exit at zero current.

Before the loop: BOOT's self-test (:mod:`.safety.selftest`), then STANDBY. One tick:

1. drain the operator's commands (queued from any thread; they never touch the bus);
2. sense: the newest motor status (an implausible encoder jump is dropped), FT300
   samples; the estimator, which runs one period behind (a status describes the
   previous tick), takes them and projects its state to now;
3. the interlocks assess everything; a trip latches FAULT (and always wins);
4. the state decides the current: STANDBY and FAULT zero (or a release ramp to zero),
   ARMED the approach, IN_CONTACT the force controller, RELEASING a force ramp-down
   (and a retract, if asked);
5. the derating interlocks limit it (temperature, end zone, current limits);
6. the loop sends it; a failed send counts toward the bus interlock.

A stop request (SIGTERM, Ctrl-C, the duration) fades an energised motor out over
``safety.stop_fade_s`` with the interlocks still watching, then sends zero.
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
from dataclasses import fields, replace
from time import perf_counter
from typing import Any, NamedTuple, Protocol

from ..clock import Clock
from ..config.app import GAIN_BOUNDS, AppConfig
from ..control.base import ForceController, clamp
from ..control.dither import Dither
from ..control.model_informed import ModelInformed
from ..control.pid import ForcePid, PidGains
from ..errors import BusError, EncodeError, QddError
from ..estimation.kalman import Estimate, ForceEstimator
from ..estimation.model import NominalModel
from ..estimation.twin import SensorlessTwin, twin_every
from ..hardware.driver import AkMotor
from ..hardware.forcesample import ForceSample
from ..protocol import make_set_origin
from ..queues import drain
from ..safety.faults import Fault, Trip
from ..safety.limits import BOUNDS as SAFETY_BOUNDS
from ..safety.limits import SafetyConfig
from ..safety.machine import SafetyMachine, Verdict
from ..safety.states import ENERGISED, State
from .loop import SPIN_SHARE, DeadlineScheduler, LoopStats
from .ratechoice import PathTimer, RateChoice, choose_rate, time_control_path
from .selftest import self_test
from .wiring import (
    build_controller,
    build_estimator,
    build_interlocks,
    fused_feedback,
    nominal_model,
)

CONTACT_DWELL_S = 0.05  # the filtered force above threshold this long declares contact
#   (single FT300 samples are too noisy: at 0.6 N noise, three in a row above 0.5 N
#   happen by chance in free air within a second)
APPROACH_ACCEL = 0.05  # m/s^2, ramp of the approach speed
APPROACH_GAIN = 200.0  # N per m/s of speed error
APPROACH_KI = 4000.0  # N per m of position lag (the integral carries the damping load)
FORCE_RATE_TAU_S = 0.005  # low-pass on the estimated force's rate of change
AUTO_ARM_WAIT_S = 2.0  # control.auto_arm: arm as soon as the checks allow, within this
GC_EVERY_TICKS = 1000
TRACK_TICKS = 64  # the probe's recent places, to find where it was at an FT300 sample
MAX_DT_S = 0.1  # beyond this the loop is not running: the status timeout trips first
SET_ZERO_BAND_M = 0.003  # set zero only this close to the home end of the travel...
SET_ZERO_SPEED_M_S = 0.001  # ...and at rest

PARAM_PREFIX = "param:"
COMPUTE_RING = 1024  # ticks of compute time kept for the link's loop statistics
#: the sections of a tick, timed in :attr:`Appliance.marks` (qdd bench loop reports them)
TICK_SECTIONS = ("estimator", "interlocks", "controller", "driver", "deferred", "observers")
#: Upper bounds for gains set at run time (a typo must not become a violent loop).
GAIN_MAX = {f"control.{k}": v for k, v in GAIN_BOUNDS.items()}
COMMANDS = ("arm", "disarm", "set_force", "release", "retract", "estop", "reset", "set_zero")


class ForceSource(Protocol):
    def poll(self) -> list[ForceSample]: ...


class NoForceSensor:
    """Sensorless operation: nothing to read."""

    def poll(self) -> list[ForceSample]:
        return []


Reply = Callable[[Verdict], None]


class Snapshot(NamedTuple):
    """What the loop shows after each tick (a named tuple: cheap to build every tick)."""

    t: float
    phase: str  # the state's name
    force_n: float  # estimated contact force
    measured_force_n: float  # latest FT300 sample
    setpoint_n: float
    position_mm: float
    current_a: float
    temperature_c: float
    rate_hz: float  # achieved
    missed: int
    faults: int = 0
    rate_target_hz: float = 0.0  # the rate the boot chose

    def line(self) -> str:
        return (f"{self.phase:<10} F={self.force_n:6.2f} N (ft {self.measured_force_n:6.2f}, "
                f"set {self.setpoint_n:5.2f})  x={self.position_mm:6.2f} mm  "
                f"I={self.current_a:+6.3f} A  T={self.temperature_c:5.1f} C  "
                f"loop={self.rate_hz:6.1f}/{self.rate_target_hz:g} Hz  missed={self.missed}")


class Appliance:
    def __init__(self, cfg: AppConfig, motor: AkMotor, force: ForceSource, clock: Clock, *,
                 controller: ForceController | None = None,
                 estimator: ForceEstimator | None = None,
                 model: NominalModel | None = None,
                 path_timer: PathTimer | None = None) -> None:
        self.cfg = cfg
        self.motor = motor
        self.force_source = force
        self.clock = clock
        self.model = model or nominal_model(cfg, motor.profile)
        self.estimator = estimator or build_estimator(cfg, self.model, motor.profile)
        self.controller = controller or build_controller(cfg, self.model)
        # fused: a sensorless twin of the estimator, so the FT300 can be doubted (being
        # sensorless, it keeps the force's slow random walk at every speed: see
        # ForceEstimator._regime)
        self._shadow_every = twin_every(cfg.control.rate_hz)
        est = self.estimator
        self._shadow = (SensorlessTwin(self.model, est.belt, est.tuning)
                        if cfg.control.feedback == "fused" else None)
        self._shadow_force = math.nan
        self._shadow_q = self._shadow_t = 0.0  # current x time, and time, since its step
        self._shadow_n = 0
        self.machine = SafetyMachine()
        self.fused = fused_feedback(cfg)
        self.interlocks = build_interlocks(cfg, self.model, motor.profile)
        self.setpoint_n = cfg.control.force_n
        self.exit_reason = ""
        self.exit_on_fault = True  # the CLI's runs end in FAULT; a linked service stays
        self.link_ok = True  # fed by the link (issue 5); watched while energised
        self.snapshot: Snapshot | None = None
        self.estimate: Estimate | None = None
        self.last_loop_stats: LoopStats | None = None
        self._commands: queue.SimpleQueue[tuple[str, float, Reply | None]] = queue.SimpleQueue()
        self._touch_time = 0.0
        self._last_two_ft = [-math.inf, -math.inf]
        self._last_ft_time = -math.inf
        self._ft_ref = (-math.inf, 0.0)  # the last FT300 sample, and the probe's place then
        self._track: deque[tuple[float, float]] = deque(maxlen=TRACK_TICKS)  # (t, x)
        self._speed_ref = 0.0
        self._speed_int = 0.0
        self._r = cfg.geometry.pulley_radius_m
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
        self._auto_arm_until = -math.inf  # auto-arm keeps trying until then
        self._arm_refused = ""
        self._missed = 0
        self._max_a = min(cfg.control.max_current_a, motor.profile.current_limit_a)
        # the damping headroom beyond max_current_a only with the FT300 watching: sensorless,
        # the headroom and the surface feed-forward ran the probe into the speed interlock
        # in the sudden movement (docs/benchmarks.md)
        self._peak_a = (min(max(cfg.control.transient_current_a, self._max_a),
                            motor.profile.current_limit_a) if self.fused else self._max_a)
        c = cfg.control
        # sensorless: keep the gearbox sliding, so its friction is known (control/dither.py)
        self._dither = Dither(c.sensorless_dither_a if not self.fused else 0.0,
                              c.sensorless_dither_hz)
        self._params = self._param_table()
        self.rate_choice: RateChoice | None = None  # set at boot
        #: times the control path for the rate choice (None: ratechoice's, real time only)
        self.path_timer = path_timer
        self._twin_in: tuple[float, bool, bool, float, float] | None = None
        #: perf_counter marks of the last tick's sections (TICK_SECTIONS), for profiling
        self.marks = [0.0] * (len(TICK_SECTIONS) + 1)
        #: the compute time (s) of the last COMPUTE_RING ticks (tick start to the end of the
        #: deferred work), one store a tick, read as percentiles by the link's thread
        self.compute_ring = array("d", [math.nan]) * COMPUTE_RING
        self._ring_i = 0

    # --- reading ------------------------------------------------------------------

    @property
    def state(self) -> State:
        return self.machine.state

    @property
    def phase(self) -> str:
        return self.machine.state.name.lower()

    # --- commands (any thread) ----------------------------------------------------

    def submit(self, command: str, value: float = math.nan, reply: Reply | None = None) -> None:
        """Queue an operator command for the next tick. ``reply`` gets the verdict on the
        loop's thread and must not block. Unknown commands are refused there, too."""
        self._commands.put((command, value, reply))

    def submit_param(self, key: str, value: float, reply: Reply | None = None) -> None:
        """Queue a parameter set (a dotted config key, see :meth:`parameters`) for the
        next tick. It is checked against the same bounds as configuration, applied
        bumplessly, and answered through ``reply`` (on the loop's thread)."""
        self._commands.put((PARAM_PREFIX + key, value, reply))

    def parameters(self) -> dict[str, float]:
        """Every tunable parameter and its value now (safe to call from any thread)."""
        return dict(self._params)

    def _drain(self, now: float) -> None:
        if self._commands.empty():  # nearly every tick: no exception raised and caught
            return
        for name, value, reply in drain(self._commands):
            if name.startswith(PARAM_PREFIX):
                verdict = self._set_param(name[len(PARAM_PREFIX):], value)
            else:
                verdict = self._execute(name, value, now)
            if reply is not None:
                reply(verdict)

    def _param_table(self) -> dict[str, float]:
        s = self.cfg.safety
        table = {f"safety.{f.name}": float(getattr(s, f.name)) for f in fields(s)
                 if f.name in SAFETY_BOUNDS}
        table["control.force_n"] = self.setpoint_n
        gains = _pid_of(self.controller)
        if gains is not None:
            g = gains.gains
            table.update({"control.kp": g.kp, "control.ki": g.ki, "control.kd": g.kd})
        return table

    def _set_param(self, key: str, value: float) -> Verdict:
        if key not in self._params:
            return Verdict.no(f"unknown parameter {key!r}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(
                value):
            return Verdict.no(f"{key}: must be a finite number, got {value!r}")
        if key == "control.force_n":
            verdict = self._set_force(value)
        elif key.startswith("control."):
            verdict = self._set_gain(key, float(value))
        else:
            verdict = self._set_safety(key.removeprefix("safety."), float(value))
        if verdict.accepted:
            self._params = self._param_table()
        return verdict

    def _set_gain(self, key: str, value: float) -> Verdict:
        pid = _pid_of(self.controller)
        if pid is None:
            return Verdict.no(f"{key}: the {self.controller.name} controller has fixed gains")
        if not 0.0 <= value <= GAIN_MAX[key]:
            return Verdict.no(f"{key}: must be within 0 .. {GAIN_MAX[key]:g}, got {value:g}")
        g = pid._pending or pid.gains
        name = key.removeprefix("control.")
        pid.set_gains(PidGains(**{**{"kp": g.kp, "ki": g.ki, "kd": g.kd}, name: value}))
        if isinstance(self.controller, ModelInformed):
            self.controller.reference_gains = None  # the operator's gains: off the schedule
        return Verdict.ok("applied bumplessly at the next tick")

    def _set_safety(self, name: str, value: float) -> Verdict:
        lo, hi = SAFETY_BOUNDS[name]
        key = f"safety.{name}"
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return Verdict.no(f"{key}: must be within {lo:g} .. {hi:g}, got {value:g}"
                              if lo is not None and hi is not None else
                              f"{key}: out of bounds ({lo}, {hi}), got {value:g}")
        old = self.cfg.safety
        typed: float | int = int(value) if isinstance(getattr(old, name), int) else value
        if isinstance(typed, int) and typed != value:
            return Verdict.no(f"{key}: must be a whole number, got {value:g}")
        changes: dict[str, Any] = {name: typed}
        new = replace(old, **changes)
        problem = _safety_problem(new, self.cfg.geometry.travel_m, self.setpoint_n)
        if problem:
            return Verdict.no(f"{key}: {problem}")
        self.cfg = replace(self.cfg, safety=new)
        self.interlocks.configure(new)
        return Verdict.ok()

    def _execute(self, name: str, value: float, now: float) -> Verdict:
        m = self.machine
        if name == "estop":
            return m.estop(now)
        if name == "arm":
            return self._arm(now, "armed by operator")
        if name == "disarm":
            return m.disarm(now)
        if name in ("release", "retract"):
            verdict = m.release(now, retract=name == "retract")
            if verdict.accepted:
                self._release_from_n = self._release_start()
            return verdict
        if name == "reset":
            verdict = m.reset(now, self._still_wrong(now))
            if verdict.accepted:
                self.interlocks.reset(now, self._missed)
                if not self.estimator.healthy():
                    self._restart_estimators(now)
            return verdict
        if name == "set_force":
            return self._set_force(value)
        if name == "set_zero":
            return self._set_zero()
        return Verdict.no(f"unknown command {name!r}; known: {', '.join(COMMANDS)}")

    def _arm(self, now: float, cause: str) -> Verdict:
        verdict = self.machine.arm(now, self._arm_refusal(), cause=cause)
        if verdict.accepted:
            self._begin_approach()
        return verdict

    def _set_force(self, value: float) -> Verdict:
        top = self.cfg.safety.setpoint_max_n()
        if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0.0:
            return Verdict.no(f"force setpoint must be a positive number of newtons, "
                              f"got {value!r}")
        if value > top:
            return Verdict.no(f"force setpoint {value:g} N above {top:g} N (the limit "
                              f"{self.cfg.safety.force_limit_n:g} N less the margin)")
        self.setpoint_n = float(value)
        if isinstance(self.controller, ModelInformed):
            self.controller.retarget(self.setpoint_n)
        return Verdict.ok()

    def _set_zero(self) -> Verdict:
        if self.machine.state is not State.STANDBY:
            return Verdict.no(f"set zero needs STANDBY, appliance is {self.machine.state.name}")
        if self.motor.profile.family != "servo":
            return Verdict.no(f"set zero is not supported by profile {self.motor.profile.name}")
        problem = self._set_zero_refusal()
        if problem:
            return Verdict.no(problem)
        try:
            self.motor.send(make_set_origin(self.motor.profile, self.motor.motor_id))
        except QddError as exc:
            return Verdict.no(f"set zero failed: {exc}")
        # the encoder jumps to zero: not a glitch
        self.interlocks.reset(self.clock.now(), self._missed)
        self._restart_estimators(self.clock.now())
        return Verdict.ok()

    def _set_zero_refusal(self) -> str:
        """Why the encoder's origin may not move here: only at rest at the home end, on a
        fresh status (at 23.7 mm the origin shifted, and the next arm tripped on travel)."""
        s = self.cfg.safety
        if self.motor.last_status is None or self.motor.status_age() > \
                self.interlocks.status_timeout_s:
            return "set zero needs a fresh motor status"
        if abs(self._x - s.travel_min_m) > SET_ZERO_BAND_M:
            return (f"set zero needs the probe at its home end (within "
                    f"{SET_ZERO_BAND_M * 1000:g} mm of {s.travel_min_m * 1000:g} mm); it is at "
                    f"{self._x * 1000:.1f} mm")
        if abs(self._v) > SET_ZERO_SPEED_M_S:
            return f"set zero needs the probe at rest (moving at {self._v * 1000:.1f} mm/s)"
        return ""

    def _restart_estimators(self, now: float) -> None:
        self.estimator.restart(now)
        if self._shadow is not None:
            self._shadow.restart(now)
            self._shadow_q = self._shadow_t = 0.0
            self._shadow_n = 0

    def _arm_refusal(self) -> str | None:
        s = self.cfg.safety
        if self.motor.status_age() > self.interlocks.status_timeout_s:
            return "no recent motor status"
        if not self.link_ok:
            return "no operator on the link"
        if not s.travel_min_m - s.end_zone_m <= self._x <= s.travel_max_m - s.end_zone_m:
            return (f"probe at {self._x * 1000:.1f} mm, outside the soft travel "
                    f"{s.travel_min_m * 1000:g} .. {(s.travel_max_m - s.end_zone_m) * 1000:g} mm")
        if self.fused and self.clock.now() - self._last_ft_time > s.ft_dropout_s:
            return "FT300 silent: fused feedback needs the force sensor"
        if self.setpoint_n > s.setpoint_max_n():
            return f"force setpoint {self.setpoint_n:g} N above {s.setpoint_max_n():g} N"
        return None

    def _still_wrong(self, now: float) -> str | None:
        """Why a fault reset must wait (None: the cause has cleared)."""
        s = self.cfg.safety
        st = self.motor.last_status
        if self.motor.status_age() > self.interlocks.status_timeout_s or st is None:
            return "no recent motor status"
        if st.error_code:
            return f"motor still reports error {st.error_code}"
        if st.temperature_c >= s.temp_derate_c:
            return f"motor at {st.temperature_c:.1f} C, not below {s.temp_derate_c:g} C"
        if self.interlocks.bus_errors:
            return "commands still failing to send"
        est = self.estimate
        if est is not None and est.force_n > s.setpoint_max_n():
            return f"contact force still {est.force_n:.1f} N"
        if self.fused and now - self._last_ft_time > s.ft_dropout_s:
            return "FT300 still silent"
        return None

    # --- one tick -----------------------------------------------------------------

    def _sense(self, now: float, dt: float) -> Estimate:
        try:
            status = self.motor.poll()
        except BusError:
            status = None
            self.interlocks.bus_result(False)
        self.estimator.advance(self._sent[1], dt)  # the filter runs one period behind
        self._new_status = status is not None
        fresh_encoder = False
        if status is not None:
            x = status.position_rad * self._r
            if self.interlocks.encoder_plausible(x):
                self._x, self._v = x, status.velocity_rad_s * self._r
                self.estimator.update_encoder(self._x, self._v, dt)
                fresh_encoder = True
        samples = self.force_source.poll()
        # the twin steps after the command (_after_send), on what this tick read
        self._twin_in = (dt, fresh_encoder, bool(samples), self._sent[1], self._sent[0])
        for s in samples:
            self.estimator.update_force(s.force_n, s.t_measured)
            if math.isfinite(s.force_n):
                self._last_ft_time = now
                self._last_two_ft = [self._last_two_ft[1], s.force_n]
                # the stopping bound starts from the smaller of the last two samples (one
                # noisy sample alone must not trip), at the place of the newer one
                self._ft_ref = (min(self._last_two_ft), self._position_at(s.t_measured))
        est = self.estimator.estimate(self._sent[0], dt)
        self._track.append((now, est.position_m))
        f = est.force_n
        if math.isfinite(self._force_prev) and math.isfinite(f):
            a = dt / (FORCE_RATE_TAU_S + dt)
            self._force_rate += a * ((f - self._force_prev) / dt - self._force_rate)
        self._force_prev = f
        return est

    def _position_at(self, t: float) -> float:
        """The probe's estimated place at time ``t`` (from the last TRACK_TICKS ticks; the
        oldest known if ``t`` is older: the bound only gets more careful)."""
        x = self._track[-1][1] if self._track else self._x
        for ti, xi in reversed(self._track):
            x = xi
            if ti <= t:
                break
        return x

    def _after_send(self) -> None:
        """After the command is on the bus, what the next ticks need but this one does not
        wait for: the filter's covariance and deferred FT300 samples (ForceEstimator.finish)
        and the sensorless twin's half step."""
        sent = self._sent  # [now, a tick ago]: the next reading's interval, the projection's
        self.estimator.finish(sent[1], sent[0])
        if self._shadow is not None and self._twin_in is not None:
            self._step_shadow(self._shadow, *self._twin_in)
            self._twin_in = None

    def _step_shadow(self, shadow: SensorlessTwin, dt: float, fresh_encoder: bool,
                     busy: bool, i_interval: float, i_now: float) -> None:
        """The sensorless twin (estimation/twin.py), decimated: it only has to notice a
        lying FT300 within tens of ms, so it steps at SHADOW_RATE_HZ with the mean
        current of the interval (every 4th tick caught the dead FT300 of the fault
        matrix after 132 ms instead of 88), its prediction on one tick and its
        correction on the next; a tick that fuses an FT300 sample (``busy``) does neither,
        so the costliest ticks do not add the twin's half to the filter's update.
        ``i_interval`` is the current in force over the interval the encoder reading
        describes, ``i_now`` the one in force since."""
        self._shadow_q += i_interval * dt
        self._shadow_t += dt
        self._shadow_n += 1
        if busy:
            return
        if shadow.pending:  # the second half of the step the last tick began
            self._shadow_force = shadow.correct(dt)
            return
        if self._shadow_n < self._shadow_every or not fresh_encoder:
            return
        span = self._shadow_t
        shadow.predict(self._shadow_q / span, span, self._x, self._v, i_now)
        self._shadow_q = self._shadow_t = 0.0
        self._shadow_n = 0

    def tick(self, now: float, dt: float) -> float:
        """One control period; returns the current to command. Marks the end of the
        estimator, interlock and controller sections in :attr:`marks`."""
        marks = self.marks
        self._drain(now)
        est = self._sense(now, dt)
        self.estimate = est
        marks[1] = perf_counter()
        m = self.machine
        m.context(est.force_n, est.position_m * 1000.0)
        trip = self._assess(now, est)
        if trip is not None and not m.faults & trip.fault:  # each cause latches once
            self._trip(trip, now)
        self._watch_link(now)
        if now <= self._auto_arm_until and m.state is State.STANDBY:
            self._auto_arm(now)
        marks[2] = perf_counter()
        amps = self._command(now, dt, est)
        marks[3] = perf_counter()
        return amps

    def _command(self, now: float, dt: float, est: Estimate) -> float:
        """What the state decides, within the derating interlocks' limits."""
        m = self.machine
        amps = self._decide(now, dt, est)
        if not math.isfinite(amps):
            self._trip(Trip(Fault.SOFTWARE, f"controller returned {amps!r}"), now)
            amps = 0.0
        if m.state not in ENERGISED:
            return 0.0  # FAULT, STANDBY, BOOT: never energised
        if m.pending is not None or self._fade_from_a is not None:
            return amps  # a ramp down from what was last sent: already within the limits
        if m.state is State.IN_CONTACT and self._dither.active:
            amps += self._dither.at(now)  # before the limits: they bound the sum
        return self.interlocks.limit_current(amps, self._max_a, position_m=est.position_m,
                                             velocity_m_s=est.velocity_m_s,
                                             peak_a=self._peak_a, motor_velocity_m_s=self._v,
                                             encoder_speed_m_s=self.estimator.progress_speed())

    def _assess(self, now: float, est: Estimate) -> Trip | None:
        st = self.motor.last_status
        pair = min(self._last_two_ft)
        return self.interlocks.assess(
            now, self.machine.state, status=st, status_age_s=self.motor.status_age(),
            new_status=self._new_status, force_n=est.force_n,
            force_rate_n_s=self._force_rate, residual_n=est.friction_residual_n,
            ft_pair_min_n=pair, ft_age_s=now - self._last_ft_time,
            ft_ref_n=self._ft_ref[0], ft_ref_x_m=self._ft_ref[1],
            position_m=est.position_m, velocity_m_s=est.velocity_m_s,
            estimator_ok=self.estimator.healthy(), missed=self._missed,
            model_force_n=self._shadow_force, ft_latest_n=self._last_two_ft[1],
            commanded_a=self._sent[1],  # in force when the status was measured
            status_surplus=self.motor.status_surplus(), setpoint_n=self.setpoint_n)

    def _auto_arm(self, now: float) -> None:
        refusal = self._arm_refusal()
        if refusal is None:
            self._auto_arm_until = -math.inf
            self._arm(now, "auto-armed")
        elif refusal != self._arm_refused:
            self._arm_refused = refusal
            self.machine.note(now, f"auto-arm waiting: {refusal}")

    def _trip(self, trip: Trip, now: float) -> None:
        self._fault_from_a = self._sent[0]
        self.machine.trip(trip, now)
        self._controlling = False

    def _watch_link(self, now: float) -> None:
        if self.link_ok:
            if self._link_handled:  # (flag arithmetic is slow: only when it changes)
                self._link_handled = False
                self.interlocks.warnings &= ~Fault.LINK_LOSS
            return
        if self._link_handled or not self.machine.energised:
            return
        self._link_handled = True
        self.interlocks.warnings |= Fault.LINK_LOSS
        policy = self.cfg.safety.link_loss_policy
        if policy != "hold" and self.machine.state is not State.RELEASING:
            self.machine.begin_release(now, f"operator link lost: {policy}",
                                       retract=policy == "retract")
            self._release_from_n = self._release_start()

    def _decide(self, now: float, dt: float, est: Estimate) -> float:
        m = self.machine
        state = m.state
        if m.pending is not None:  # a release-policy trip: ramp down, then FAULT
            frac = 1.0 - (now - m.since) / max(self.cfg.safety.fault_ramp_s, 1e-9)
            if frac <= 0.0:
                m.latch_pending(now)
                return 0.0
            return self._fault_from_a * frac
        if self._fade_from_a is not None and state is State.RELEASING:
            frac = 1.0 - (now - m.since) / max(self.cfg.safety.stop_fade_s, 1e-9)
            return self._fade_from_a * max(0.0, frac)
        if state is State.ARMED:
            return self._approach(now, dt, est)
        if state is State.IN_CONTACT:
            return self.controller.step(self.setpoint_n, est, dt)
        if state is State.RELEASING:
            return self._release(now, dt, est)
        return 0.0

    def _approach(self, now: float, dt: float, est: Estimate) -> float:
        c, s = self.cfg.control, self.cfg.safety
        if self._touching(now, est):
            self.machine.contact(now, est.force_n)
            self.controller.start(self._last_current(), self.setpoint_n, est)
            self._controlling = True
            return self.controller.step(self.setpoint_n, est, dt)
        if self._x >= s.travel_max_m - s.end_zone_m:
            self.machine.begin_release(now, "no surface within the soft travel: retracting",
                                       retract=True)
            self._release_from_n = 0.0
            self._begin_approach()
            return 0.0
        return self._speed_current(c.approach_speed_m_s, dt)

    def _touching(self, now: float, est: Estimate) -> bool:
        if est.force_n < self.cfg.control.contact_threshold_n:
            self._touch_time = now
        return now - self._touch_time >= CONTACT_DWELL_S

    def _release_start(self) -> float:
        """The setpoint a release ramps down from: the current one, in contact."""
        return self.setpoint_n if self._controlling else 0.0

    def _release(self, now: float, dt: float, est: Estimate) -> float:
        """Ramp the force setpoint down; then retract (if asked) or zero, then STANDBY."""
        m, s, c = self.machine, self.cfg.safety, self.cfg.control
        elapsed = now - m.since
        if elapsed > s.release_timeout_s:
            self._controlling = False
            m.released(now, "release timed out: zero current")
            return 0.0
        target = self._release_from_n - s.release_rate_n_s * elapsed
        if self._controlling and target > c.contact_threshold_n:
            return self.controller.step(target, est, dt)
        if self._controlling:  # the ramp is done: let go
            self._controlling = False
            self._begin_approach()
        if not m.retract:
            m.released(now, "released")
            return 0.0
        if self._x <= s.travel_min_m + s.end_zone_m:
            m.released(now, "retracted")
            return 0.0
        return self._speed_current(-c.approach_speed_m_s, dt)

    def _begin_approach(self) -> None:
        self._speed_ref = 0.0
        self._speed_int = 0.0
        self._touch_time = self.clock.now()

    def _last_current(self) -> float:
        last = self.motor.last_command_current_a
        return 0.0 if last is None else last

    def _speed_current(self, speed: float, dt: float) -> float:
        """Move at ``speed`` (signed): friction/gravity feed-forward + speed PI, the
        speed reference ramped so the probe's inertia does not look like contact."""
        step = APPROACH_ACCEL * dt
        self._speed_ref = max(self._speed_ref - step, min(self._speed_ref + step, speed))
        m = self.model
        sign = 1.0 if speed >= 0 else -1.0
        ff_n = sign * (m.gear_coulomb_n + m.rail_coulomb_n) - m.gravity_n
        err = self._speed_ref - self._v
        self._speed_int = max(-10.0, min(10.0, self._speed_int + APPROACH_KI * err * dt))
        i = (ff_n + APPROACH_GAIN * err + self._speed_int) / m.force_per_amp
        return clamp(i, self.cfg.control.max_current_a)

    # --- the loop -----------------------------------------------------------------

    def boot(self) -> None:
        """BOOT: the self-test and the choice of rate (ratechoice.py), then STANDBY (or
        FAULT naming what failed)."""
        choice = self._choose_rate()  # first: the self-test's status must be fresh after it
        period = 1.0 / (choice.rate_hz or self.cfg.control.rate_hz)
        problem = self_test(self.motor, self.clock, self.cfg.safety, period_s=period)
        if problem is None and choice.rate_hz is None:
            problem = choice.reason
        now = self.clock.now()
        self.rate_choice = choice
        if choice.rate_hz is not None:
            self._apply_rate(choice.rate_hz)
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
        matrices (computed now, not in the loop)."""
        self.cfg = replace(self.cfg, control=replace(self.cfg.control, rate_hz=rate_hz))
        self._shadow_every = twin_every(rate_hz)
        self.interlocks.set_rate(rate_hz)
        self.estimator.prepare(1.0 / rate_hz)
        self.estimator.split_phase(1.0 / rate_hz)
        if self._shadow is not None:
            self._shadow.prepare(1.0 / rate_hz)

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
        st, est = self.motor.last_status, self.estimate
        self.snapshot = Snapshot(
            t=now, phase=self.machine.state.name,
            force_n=est.force_n if est else 0.0,
            measured_force_n=est.measured_force_n if est else math.nan,
            setpoint_n=self.setpoint_n,
            position_mm=est.position_m * 1000.0 if est else self._x * 1000.0,
            current_a=amps,
            temperature_c=st.temperature_c if st else math.nan,
            rate_hz=sched.stats.rate_hz, missed=sched.stats.missed,
            faults=self.machine.faults.value | self.interlocks.warnings.value,
            rate_target_hz=self.cfg.control.rate_hz,
        )


def _pid_of(controller: ForceController) -> ForcePid | None:
    """The tunable PID inside a controller, if it has one."""
    if isinstance(controller, ForcePid):
        return controller
    if isinstance(controller, ModelInformed):
        return controller.pid
    return None


def _safety_problem(s: SafetyConfig, travel_m: float, setpoint_n: float) -> str:
    """The cross-checks config applies, for a parameter set at run time."""
    if s.travel_max_m > travel_m:
        return f"travel_max_m must be inside the rail (<= {travel_m:g} m)"
    if s.travel_min_m >= s.travel_max_m:
        return "travel_min_m must be below travel_max_m"
    if s.temp_derate_c >= s.temp_trip_c:
        return "temp_derate_c must be below temp_trip_c"
    if setpoint_n > s.setpoint_max_n():
        return (f"the force setpoint {setpoint_n:g} N would be above the limit less the "
                f"margin ({s.setpoint_max_n():g} N)")
    return ""
