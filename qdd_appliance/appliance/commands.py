"""The operator's side of the appliance: commands and parameter sets, queued from any
thread and applied on the loop's at the start of a tick, each answered with a verdict;
the checks before arming, before a fault reset and before the encoder's origin moves.
A mixin of :class:`~.core.Appliance`: the attributes below are the appliance's."""

from __future__ import annotations

import logging
import math
import queue
from collections.abc import Callable
from dataclasses import fields, replace
from typing import Any

from ..config.app import GAIN_BOUNDS
from ..config.profilefile import profile_problems
from ..control.base import ForceController
from ..control.forceprofile import ForceProfile
from ..control.model_informed import ModelInformed
from ..control.pid import ForcePid, PidGains
from ..errors import QddError
from ..estimation.kalman import Estimate, ForceEstimator
from ..estimation.twin import SensorlessTwin
from ..hardware.estop import EstopInput
from ..protocol import make_set_origin
from ..queues import drain
from ..safety.interlocks import Interlocks
from ..safety.limits import BOUNDS as SAFETY_BOUNDS
from ..safety.limits import SafetyConfig, looser, runtime_problem, set_problems
from ..safety.machine import Verdict
from ..safety.states import State
from .motion import Motion
from .profileplayer import ProfilePlayer

SET_ZERO_BAND_M = 0.003  # set zero only this close to the home end of the travel...
SET_ZERO_SPEED_M_S = 0.001  # ...and at rest
PARAM_PREFIX = "param:"
PROFILE_COMMAND = "profile"  # a profile waits in the profile inbox
#: Upper bounds for gains set at run time (a typo must not become a violent loop).
GAIN_MAX = {f"control.{k}": v for k, v in GAIN_BOUNDS.items()}
COMMANDS = ("arm", "disarm", "set_force", "release", "retract", "estop", "reset", "set_zero")

Reply = Callable[[Verdict], None]
log = logging.getLogger(__name__)


class OperatorCommands(Motion):
    _commands: queue.SimpleQueue[tuple[str, float, Reply | None]]
    _params: dict[str, float]
    _profiles: queue.SimpleQueue[tuple[ForceProfile | None, Reply | None]]
    _retarget_n: float
    force_profile: ProfilePlayer | None
    _safety_at_start: SafetyConfig
    _last_ft_time: float
    _missed: int
    _shadow: SensorlessTwin | None
    _shadow_n: int
    _shadow_q: float
    _shadow_t: float
    estimate: Estimate | None
    estimator: ForceEstimator
    fused: bool
    interlocks: Interlocks
    link_ok: bool
    estop_input: EstopInput | None

    def submit(self, command: str, value: float = math.nan, reply: Reply | None = None) -> None:
        """Queue an operator command for the next tick. ``reply`` gets the verdict on the
        loop's thread and must not block. Unknown commands are refused there, too."""
        self._commands.put((command, value, reply))

    def submit_profile(self, profile: ForceProfile | None, reply: Reply | None = None) -> None:
        """Queue a force profile to play in contact (None: stop the one playing). It is
        checked against the bounds at the next tick (config/profilefile.py) and answered
        through ``reply``; a set-force, a release or a trip ends it."""
        self._profiles.put((profile, reply))
        self._commands.put((PROFILE_COMMAND, math.nan, None))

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
            if name == PROFILE_COMMAND:
                self._load_profile(now)
                continue
            if name.startswith(PARAM_PREFIX):
                verdict = self._set_param(name[len(PARAM_PREFIX):], value)
            else:
                verdict = self._execute(name, value, now)
            if reply is not None:
                reply(verdict)

    def _load_profile(self, now: float) -> None:
        profile, reply = self._profiles.get_nowait()
        if profile is None:
            self.force_profile = None
            verdict = Verdict.ok("profile stopped")
        else:
            problems = profile_problems(profile, self.cfg)
            if problems:
                verdict = Verdict.no(f"profile {profile.name or '(unnamed)'} refused: "
                                     + "; ".join(problems))
            elif self.machine.state not in (State.ARMED, State.IN_CONTACT, State.STANDBY):
                verdict = Verdict.no(f"a profile needs STANDBY, ARMED or IN_CONTACT, "
                                     f"appliance is {self.machine.state.name}")
            else:
                self.force_profile = ProfilePlayer(profile)
                self.machine.note(now, f"profile {profile.name or '(unnamed)'}: "
                                       f"{profile.duration_s:.1f} s, "
                                       f"{profile.floor_n():.2f}-{profile.peak_n():.2f} N")
                verdict = Verdict.ok()
        if reply is not None:
            reply(verdict)

    def _profile_setpoint(self, now: float, est: Estimate) -> None:
        """In contact, while a profile plays: its setpoint (the gains follow it)."""
        player = self.force_profile
        assert player is not None
        sp = player.setpoint(now, est, self.cfg.safety.setpoint_max_n())
        self.setpoint_n = sp
        if isinstance(self.controller, ModelInformed) and abs(sp - self._retarget_n) > 0.5:
            self._retarget_n = sp
            self.controller.retarget(sp)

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
        g = pid.next_gains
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
        problem = runtime_problem(name, typed)
        if problem:
            return Verdict.no(f"{key}: {problem}")
        changes: dict[str, Any] = {name: typed}
        new = replace(old, **changes)
        problem = _safety_problem(new, self.cfg.geometry.travel_m, self.setpoint_n)
        if not problem:
            before = set_problems(old)  # a problem the config already had is not this set's
            problem = next((why for k, why in set_problems(new).items() if k not in before), "")
        if problem:
            return Verdict.no(f"{key}: {problem}")
        self.cfg = replace(self.cfg, safety=new)
        self.interlocks.configure(new)
        started = getattr(self._safety_at_start, name)
        if looser(name, typed, started):
            cause = (f"{key} LOOSENED to {typed:g} (was {started:g} at start): it protects "
                     "less; reverted at restart unless set in the config file")
            log.warning(cause)
            self.machine.note(self.clock.now(), cause, float(typed))
            return Verdict.ok(cause)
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
        self.force_profile = None  # the operator's setpoint ends a profile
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
        if self.estop_input is not None and self.estop_input.pressed:
            return "the emergency stop is pressed"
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
        """Why a fault reset must wait (None: the cause has cleared). A reset never
        restarts motion: the appliance goes to STANDBY and waits to be armed."""
        s = self.cfg.safety
        if self.estop_input is not None and self.estop_input.pressed:
            return "the emergency stop is still pressed (or its line broken)"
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


__all__ = ["COMMANDS", "GAIN_MAX", "PARAM_PREFIX", "SET_ZERO_BAND_M", "SET_ZERO_SPEED_M_S",
           "OperatorCommands", "Reply"]
