"""The soak's script (bench/soak.py): the faults it draws from, and the seeded operator
that plays a long trial: setpoint changes, gain tweaks, pauses, commands that must be
refused, a fault every few minutes, its clearing, the reset and the arm after it."""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..appliance.core import Appliance
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile
from ..safety.faults import Fault, fault_names
from ..safety.machine import Verdict
from ..safety.states import State

if TYPE_CHECKING:
    from .soak import SoakReport

DETECT_S = 2.5  # an injected fault must be latched by then (a dead FT300: 2 s)
RESUME_S = 8.0  # reset + arm -> in contact again
RESET_RETRY_S = 1.0  # a refused reset (the cause is still seen) is retried this often
CLEAR_AFTER_S = 0.5  # the fault's cause is removed this long after its detection
FAULT_CURRENT_S = 0.030  # in FAULT for this long: the motor must carry no current
MAX_REPORTED = 20  # violations described (all are counted)
SETPOINTS_N = (2.5, 4.0, 5.0, 7.5, 10.0)


@dataclass(frozen=True, slots=True)
class FaultKind:
    name: str
    flags: Fault  # any of these latched = detected
    inject: Callable[[Appliance, VirtualPlant], None]
    clear: Callable[[Appliance, VirtualPlant], None]


def _hook(name: str, value: Any) -> tuple[Callable[[Appliance, VirtualPlant], None],
                                          Callable[[Appliance, VirtualPlant], None]]:
    def inject(app: Appliance, plant: VirtualPlant) -> None:
        setattr(plant.faults, name, value)

    def clear(app: Appliance, plant: VirtualPlant) -> None:
        plant.faults.clear()

    return inject, clear


def _nothing(app: Appliance, plant: VirtualPlant) -> None:
    """Nothing to clear: the cause was an event, not a condition."""


def _spike_burst(app: Appliance, plant: VirtualPlant) -> None:
    plant.faults.ft_spike_n, plant.faults.ft_spike_samples = 30.0, 4


def _estop(app: Appliance, plant: VirtualPlant) -> None:
    app.submit("estop")


def fault_kinds(profile: FirmwareProfile, estop_line: Any) -> list[FaultKind]:
    """The faults the soak draws from. ``estop_line``: the mock GPIO pin of the
    hardware e-stop (driven high = pressed), or None to leave that one out."""
    code = min(c for c in profile.error_codes if c)
    kinds = [
        FaultKind("can-silence", Fault.STATUS_TIMEOUT, *_hook("silent", True)),
        FaultKind(f"motor-error-{code}", Fault.MOTOR_ERROR, *_hook("error_code", code)),
        FaultKind("frozen-status", Fault.STATUS_FROZEN, *_hook("freeze_status", True)),
        FaultKind("encoder-glitch-burst", Fault.TRAVEL, *_hook("encoder_glitch_frames", 8)),
        FaultKind("ft300-dropout", Fault.FT_DROPOUT, *_hook("ft_dropout", True)),
        # a dead FT300: the controller pushes blind; at a high setpoint the force limit
        # may see it before the disagreement does
        FaultKind("ft300-reads-zero", Fault.FT_DISAGREE | Fault.FORCE_LIMIT,
                  *_hook("ft_gain", 0.0)),
        FaultKind("ft300-spike-burst", Fault.FORCE_LIMIT, _spike_burst, _nothing),
        FaultKind("operator-estop", Fault.ESTOP, _estop, _nothing),
    ]
    if estop_line is not None:
        kinds.append(FaultKind("hardware-estop", Fault.ESTOP,
                               lambda a, p: estop_line.drive_high(),
                               lambda a, p: estop_line.drive_low()))
    return kinds


class Operator:
    """The seeded script: commands, faults, resets (see the module)."""

    def __init__(self, app: Appliance, plant: VirtualPlant, report: SoakReport,
                 kinds: list[FaultKind], *, seed: int, fault_every_s: float,
                 command_every_s: float) -> None:
        self.app, self.plant, self.report, self.kinds = app, plant, report, kinds
        self.rng = random.Random(seed)
        self.fault_every_s, self.command_every_s = fault_every_s, command_every_s
        self.phase = "run"  # run | fault | clear | reset | resume
        self.fault: FaultKind | None = None
        self.t_phase = 0.0
        self.next_fault = self._after(fault_every_s)
        self.next_command = self._after(command_every_s)
        self.next_reset = math.inf
        self.outstanding: list[str] = []
        self.resets_accepted = 0
        self.detected: list[Fault] = []  # the flags that detected each injected fault

    def _after(self, mean_s: float) -> float:
        return self.rng.uniform(0.5, 1.5) * mean_s

    def _submit(self, command: str, value: float = math.nan, *,
                param: bool = False, expect: bool | None = None) -> None:
        r, before = self.report, self.app.setpoint_n
        r.commands += 1
        self.outstanding.append(command)

        def reply(v: Verdict) -> None:
            r.verdicts += 1
            if command in self.outstanding:
                self.outstanding.remove(command)
            if not v.accepted:
                r.refused += 1
                if command in ("set_force", "control.force_n") and self.app.setpoint_n != before:
                    r.violate(self.app.clock.now(), f"refused {command} changed the setpoint")
            if expect is not None and v.accepted != expect:
                r.violate(self.app.clock.now(),
                          f"{command} {value:g}: {'accepted' if v.accepted else 'refused'} "
                          f"({v.reason}), expected {'accepted' if expect else 'refused'}")
            if command == "reset" and v.accepted:
                self.resets_accepted += 1

        if param:
            self.app.submit_param(command, value, reply)
        else:
            self.app.submit(command, value, reply)

    def on_tick(self, now: float) -> None:
        getattr(self, f"_{self.phase}")(now)

    def _run(self, now: float) -> None:
        app = self.app
        if now >= self.next_fault and app.state is State.IN_CONTACT:
            self.fault = self.rng.choice(self.kinds)
            inj = self.report.faults_injected
            inj[self.fault.name] = inj.get(self.fault.name, 0) + 1
            self.fault.inject(app, self.plant)
            self.phase, self.t_phase = "fault", now
            return
        if now >= self.next_command:
            self.next_command = now + self._after(self.command_every_s)
            self._operator_command(now)
        if app.state is State.STANDBY and now - app.machine.since > 1.0:
            self._submit("arm")  # after a pause
            self.phase, self.t_phase = "resume", now

    def _operator_command(self, now: float) -> None:
        pick = self.rng.random()
        if pick < 0.5:
            self._submit("set_force", self.rng.choice(SETPOINTS_N), expect=True)
        elif pick < 0.65:
            kp = self.app.parameters().get("control.kp")
            if kp is not None:
                self._submit("control.kp", kp * self.rng.uniform(0.9, 1.1), param=True)
        elif pick < 0.75:
            self._submit("set_force", self.rng.choice((50.0, -1.0, math.nan)), expect=False)
        elif pick < 0.82:
            self._submit("safety.no_such_key", 1.0, param=True, expect=False)
        elif self.app.state is State.IN_CONTACT:
            self._submit("release")

    def _fault(self, now: float) -> None:
        assert self.fault is not None
        m = self.app.machine
        if m.faults & self.fault.flags:
            self.report.faults_detected += 1
            self.detected.append(m.faults & self.fault.flags)
            self.phase, self.t_phase = "clear", now
        elif now - self.t_phase > DETECT_S:
            self.report.violate(now, f"{self.fault.name} not detected within {DETECT_S:g} s "
                                     f"(state {m.state.name}, latched "
                                     f"{fault_names(m.faults) or 'nothing'})")
            self.phase, self.t_phase = "clear", now

    def _clear(self, now: float) -> None:
        assert self.fault is not None
        if now - self.t_phase >= CLEAR_AFTER_S:
            self.fault.clear(self.app, self.plant)
            self.phase, self.t_phase, self.next_reset = "reset", now, now + CLEAR_AFTER_S

    def _reset(self, now: float) -> None:
        app = self.app
        if app.state is State.STANDBY:
            self.report.resets += 1
            self._submit("arm")
            self.phase, self.t_phase = "resume", now
        elif app.state is State.FAULT and now >= self.next_reset:
            self.next_reset = now + RESET_RETRY_S
            self._submit("reset")
        elif now - self.t_phase > RESUME_S:
            self.report.violate(now, f"no reset after {self.fault.name if self.fault else '?'}"
                                     f" within {RESUME_S:g} s (state {app.state.name})")
            self.phase = "run"

    def _resume(self, now: float) -> None:
        app = self.app
        if app.state is State.IN_CONTACT:
            self.phase = "run"
            if self.fault is not None:  # back from a fault (not from a pause): the next one
                self.fault = None
                self.next_fault = now + self._after(self.fault_every_s)
        elif now - self.t_phase > RESUME_S:
            self.report.violate(now, f"not back in contact {RESUME_S:g} s after arming "
                                     f"(state {app.state.name}: {app.machine.fault_cause})")
            self.phase, self.t_phase = ("reset" if app.state is State.FAULT else "run"), now


__all__ = ["DETECT_S", "FAULT_CURRENT_S", "MAX_REPORTED", "RESUME_S", "FaultKind", "Operator",
           "fault_kinds"]
