"""The soak: a long lockstep run on the breathing plant with an operator and a fault
injector at work, and the safety invariants checked at every tick.

A seeded script plays what a long trial sees: setpoint changes, gain tweaks, pauses
(release, arm again), commands that must be refused (an out-of-range force, an unknown
parameter), and every few minutes a fault: the motor or the bus (silence, an error
code, a frozen status), the encoder (a glitch burst), the FT300 (dropout, a dead sensor
streaming zeros, a spike burst), an operator's e-stop, the hardware e-stop's GPIO line
(gpiozero's mock pins). Each fault is cleared once it has been detected, the operator
resets (retrying while the appliance still sees the cause) and arms again.

Commands enter through :meth:`Appliance.submit` / :meth:`Appliance.submit_param`, the
entry the link service uses (a real zenoh session would make the run non-deterministic;
the link has its own tests and fault rows).

Checked at every tick (a violation is counted and the first few are described):

- the true contact force never exceeds the force limit for more than one tick in a row;
- no non-zero current is sent in BOOT, STANDBY or FAULT, and none above the current limit;
- 30 ms into FAULT the motor carries no current;
- every injected fault is detected (its flag latched) within ``DETECT_S``;
- after a reset and an arm the probe is back in contact within ``RESUME_S``;
- every command gets exactly one verdict, and a refused set-force changes nothing.

At the end the event log (everything the machine handed its listeners: what the link
and the journal see) is checked complete: sequence numbers without a gap, each event
starting where the previous one ended, every state the ticks saw in it, every injected
fault and every accepted reset in it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from itertools import pairwise
from typing import Any

from ..app.rig import configured_rig
from ..appliance.core import Appliance
from ..config.app import AppConfig
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile
from ..safety.faults import Fault, fault_names
from ..safety.states import Event, State
from .faultrows import SURFACE_M
from .soakscript import FAULT_CURRENT_S, MAX_REPORTED, FaultKind, Operator, fault_kinds


@dataclass(slots=True)
class SoakReport:
    simulated_s: float
    ticks: int = 0
    faults_injected: dict[str, int] = field(default_factory=dict)
    faults_detected: int = 0
    resets: int = 0
    commands: int = 0
    verdicts: int = 0
    refused: int = 0
    contact_s: float = 0.0
    max_true_force_n: float = 0.0
    max_current_sent_a: float = 0.0
    events: int = 0
    event_log_complete: bool = False
    violations: int = 0
    findings: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.violations == 0 and self.event_log_complete

    def violate(self, now: float, what: str) -> None:
        self.violations += 1
        if len(self.findings) < MAX_REPORTED:
            self.findings.append(f"t={now:.3f} s: {what}")

    def as_json(self) -> dict[str, Any]:
        return {"passed": self.passed, "simulated_s": round(self.simulated_s, 3),
                "ticks": self.ticks, "faults_injected": dict(sorted(
                    self.faults_injected.items())),
                "faults_total": sum(self.faults_injected.values()),
                "faults_detected": self.faults_detected, "resets": self.resets,
                "commands": self.commands, "verdicts": self.verdicts,
                "refused": self.refused,
                "contact_share": round(self.contact_s / max(self.simulated_s, 1e-9), 4),
                "max_true_force_n": round(self.max_true_force_n, 3),
                "max_current_sent_a": round(self.max_current_sent_a, 3),
                "events": self.events, "event_log_complete": self.event_log_complete,
                "violations": self.violations, "findings": self.findings}


class Invariants:
    """The per-tick checks (see the module)."""

    def __init__(self, app: Appliance, plant: VirtualPlant, report: SoakReport) -> None:
        self.app, self.plant, self.report = app, plant, report
        self.limit_n = app.cfg.safety.force_limit_n
        self.max_a = app.cfg.control.max_current_a + 1e-9
        self.peak_a = max(self.max_a, app.cfg.control.transient_current_a + 1e-9)
        self.over_run = 0
        self.seen_states: list[State] = [app.state]

    def check(self, now: float, period: float) -> None:
        app, r = self.app, self.report
        state, sent = app.state, app.sent_a
        if state is not self.seen_states[-1]:
            self.seen_states.append(state)
        f = self.plant.state.contact_n
        r.max_true_force_n = max(r.max_true_force_n, f)
        self.over_run = self.over_run + 1 if f > self.limit_n else 0
        if self.over_run == 2:
            r.violate(now, f"true force {f:.2f} N above the {self.limit_n:g} N limit "
                           "two ticks in a row")
        r.max_current_sent_a = max(r.max_current_sent_a, abs(sent))
        if sent and state in (State.BOOT, State.STANDBY, State.FAULT):
            r.violate(now, f"{sent:+.3f} A sent in {state.name}")
        if abs(sent) > self.peak_a:
            r.violate(now, f"{sent:+.3f} A sent, above the {self.peak_a:g} A limit")
        if (state is State.FAULT and now - app.machine.since > FAULT_CURRENT_S
                and abs(self.plant.state.current_a) > 0.05):
            r.violate(now, f"motor carries {self.plant.state.current_a:.2f} A "
                           f"{(now - app.machine.since) * 1e3:.0f} ms into FAULT")
        if state is State.IN_CONTACT:
            r.contact_s += period
        r.ticks += 1


def check_event_log(events: list[Event], seen: list[State], report: SoakReport,
                    accepted_resets: int, detected: list[Fault]) -> None:
    """The end-of-run completeness checks (see the module)."""
    report.events = len(events)
    problems: list[str] = []
    for prev, ev in pairwise(events):
        if ev.seq != prev.seq + 1:
            problems.append(f"event sequence jumps from {prev.seq} to {ev.seq}")
        if ev.from_state is not prev.to_state:
            problems.append(f"event {ev.seq} starts in {ev.from_state.name}, the previous "
                            f"ended in {prev.to_state.name}")
    states = iter([events[0].from_state, *(ev.to_state for ev in events)] if events else [])
    if not all(any(s is t for t in states) for s in seen):
        problems.append("a state the ticks saw is missing from the event log")
    latched = Fault.NONE
    for ev in events:
        latched |= Fault(ev.faults)
    for flags in detected:
        if not latched & flags:
            problems.append(f"a detected {fault_names(flags)} is not in the event log")
    resets = sum(1 for ev in events if ev.from_state is State.FAULT
                 and ev.to_state is State.STANDBY)
    if resets != accepted_resets:
        problems.append(f"{accepted_resets} resets accepted, {resets} in the event log")
    for p in problems[:MAX_REPORTED]:
        report.violate(report.simulated_s, p)
    report.event_log_complete = not problems


def soak_config(cfg: AppConfig) -> AppConfig:
    return replace(cfg, control=replace(cfg.control, force_n=5.0, auto_arm=True),
                   sim=replace(cfg.sim, enabled=True, motion_start_s=2.0,
                               params=replace(cfg.sim.params, surface_m=SURFACE_M)))


def run_soak(cfg: AppConfig, profile: FirmwareProfile, *, seconds: float, seed: int = 1,
             fault_every_s: float = 180.0, command_every_s: float = 20.0,
             progress: Callable[[float], None] | None = None,
             kinds: Callable[[FirmwareProfile, Any], list[FaultKind]] = fault_kinds,
             ) -> SoakReport:
    """Soak for ``seconds`` of simulated time; ``progress`` gets simulated seconds;
    ``kinds`` gives the faults drawn from (:func:`fault_kinds`)."""
    from gpiozero.pins.mock import MockFactory

    from ..hardware.estop import GpioEstop

    cfg = soak_config(cfg)
    sim = configured_rig(cfg, profile, motion="breathing", seed=seed, prefix="soak")
    factory = MockFactory()
    try:
        estop = GpioEstop(17, pin_factory=factory)
        line = factory.pin(17)
        line.drive_low()  # wired and closed: not pressed
        app = sim.appliance(cfg, estop=estop)
        app.exit_on_fault = False  # a linked service stays up in FAULT
        report = SoakReport(simulated_s=seconds)
        events: list[Event] = []
        app.machine.listeners.append(events.append)
        watch = Invariants(app, sim.plant, report)
        op = Operator(app, sim.plant, report, kinds(profile, line), seed=seed,
                      fault_every_s=fault_every_s, command_every_s=command_every_s)
        _drive(app, sim.plant, watch, op, seconds, progress)
        if op.outstanding:
            report.violate(seconds, f"{len(op.outstanding)} commands without a verdict: "
                                    f"{op.outstanding[:5]}")
        check_event_log(events, watch.seen_states, report, op.resets_accepted, op.detected)
        return report
    finally:
        sim.close()


def _drive(app: Appliance, plant: VirtualPlant, watch: Invariants, op: Operator,
           seconds: float, progress: Callable[[float], None] | None) -> None:
    stop = threading.Event()
    period = 1.0 / app.cfg.control.rate_hz
    last = [0.0]

    def on_tick(now: float) -> None:
        watch.check(now, period)
        op.on_tick(now)
        if progress is not None and now - last[0] >= 10.0:
            progress(now - last[0])
            last[0] = now
        if now >= seconds:
            stop.set()

    app.run(stop, on_tick=on_tick)
    if progress is not None:
        progress(max(seconds - last[0], 0.0))


def table(report: SoakReport) -> str:
    r = report
    lines = [f"simulated {r.simulated_s:.0f} s, {r.ticks} ticks, in contact "
             f"{100 * r.contact_s / max(r.simulated_s, 1e-9):.1f} % of the time",
             f"faults injected {sum(r.faults_injected.values())}, detected "
             f"{r.faults_detected}, resets {r.resets}: "
             + ", ".join(f"{k} x{v}" for k, v in sorted(r.faults_injected.items())),
             f"commands {r.commands}, verdicts {r.verdicts} ({r.refused} refused)",
             f"peak true force {r.max_true_force_n:.2f} N, peak current sent "
             f"{r.max_current_sent_a:.2f} A",
             f"events {r.events}, log {'complete' if r.event_log_complete else 'INCOMPLETE'}",
             f"invariant violations: {r.violations}"]
    lines += [f"  {f}" for f in r.findings]
    lines.append("pass" if r.passed else "FAIL")
    return "\n".join(lines)


__all__ = ["FaultKind", "SoakReport", "check_event_log", "fault_kinds", "run_soak", "table"]
