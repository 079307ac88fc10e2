"""The fault-injection matrix: every fault the appliance must survive, on the plant.

Each row runs the appliance in lockstep on the virtual plant (the probe starts close
to a still surface, so contact comes within a second), injects one fault through the
plant's :class:`~qdd_appliance.plant.faults.FaultHooks` (or the bus, the clock, the
operator) once the appliance holds force, and measures:

- when it was detected: the first event after the fault became detectable that
  latches the expected fault flag (or reaches the expected state), in control
  periods and ms, against the row's bound;
- the state reached at the end, and the fault flags latched;
- the true contact force: its peak after injection, and how many ticks it spent
  above the hard limit (at most one is allowed);
- the bus: no non-zero current was sent while in FAULT or STANDBY, the last command
  is zero current, and the plant's motor current has fallen to zero.

``qdd bench faults`` prints one line per row; the tests run every row and assert it
passed. Rows are data: :func:`rows` builds the list for a profile.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from ..app.rig import configured_rig
from ..config.app import AppConfig, check_config
from ..hardware.bus import BusConfig
from ..hardware.safestop import safe_stop
from ..plant.disturbance import Sudden
from ..protocol.profiles import FirmwareProfile
from ..safety.faults import fault_names
from ..safety.states import State
from .faultrows import SURFACE_M, Rig, Row, rows

CONTACT_WAIT_S = 3.0  # the appliance must be IN_CONTACT by then
TARGET_N = 5.0
SETTLE_S = 0.5  # inject this long after contact, once the force has settled


@dataclass(slots=True)
class Result:
    name: str
    passed: bool
    state: str
    faults: list[str]
    detected_periods: float | None
    detected_ms: float | None
    bound_periods: float | None
    peak_force_n: float
    ticks_over_limit: int
    energised_while_safe: int
    last_current_a: float | None
    motor_current_a: float
    why: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        return {"name": self.name, "passed": self.passed, "state": self.state,
                "faults": self.faults, "detected_ms": _round(self.detected_ms),
                "detected_periods": _round(self.detected_periods),
                "bound_periods": _round(self.bound_periods),
                "peak_force_n": round(self.peak_force_n, 2),
                "ticks_over_limit": self.ticks_over_limit,
                "energised_while_safe": self.energised_while_safe,
                "last_current_a": self.last_current_a,
                "motor_current_a": round(self.motor_current_a, 4), "why": self.why}


def _round(v: float | None) -> float | None:
    return None if v is None else round(v, 1)


# --- running a row ------------------------------------------------------------------


def fault_config(cfg: AppConfig, surface_m: float = SURFACE_M) -> AppConfig:
    return replace(cfg, control=replace(cfg.control, force_n=TARGET_N, auto_arm=True),
                   sim=replace(cfg.sim, enabled=True,
                               params=replace(cfg.sim.params, surface_m=surface_m)))


def run_row(cfg: AppConfig, profile: FirmwareProfile, row: Row, *, seed: int = 1) -> Result:
    cfg = fault_config(cfg, row.surface_m)
    if row.kind == "config":
        return _config_row(cfg, row)
    if row.kind == "boot":  # the self-test's checks: on, and the row's hooks before boot
        cfg = replace(cfg, safety=replace(cfg.safety, verify_firmware_timeout=True))
    sim = configured_rig(cfg, profile, motion="none", seed=seed, prefix="faults")
    try:
        app = sim.appliance(cfg)
        rig = Rig(cfg, app, sim.plant, sim.clock, threading.Event(), bus_cfg=sim.bus_cfg)
        if row.kind == "kill":
            return _kill_row(rig, row, sim.bus_cfg, profile)
        if row.kind == "boot":
            return _boot_row(rig, row)
        return _loop_row(rig, row)
    finally:
        sim.close()


def _loop_row(rig: Rig, row: Row) -> Result:
    app, plant, cfg = rig.app, rig.plant, rig.cfg
    limit = cfg.safety.force_limit_n
    peak, over, hot = [0.0], [0], [0]
    why: list[str] = []

    def on_tick(now: float) -> None:
        if math.isnan(rig.t_inject):
            if app.state is State.IN_CONTACT and now - app.machine.since > SETTLE_S:
                rig.t_inject = now
                if row.motion == "sudden":
                    plant.physics.disturbance = Sudden(start_s=now)
                row.inject(rig)
            elif now > CONTACT_WAIT_S + row.surface_m / cfg.control.approach_speed_m_s:
                rig.stop.set()
            return
        if row.watch is not None:
            row.watch(rig, now)
        f = plant.state.contact_n
        peak[0] = max(peak[0], f)
        over[0] += f > limit
        if app.state in (State.FAULT, State.STANDBY) and app.sent_a:
            hot[0] += 1
        if now >= rig.t_inject + row.after_s and rig.state_at_end is None:
            rig.state_at_end = app.state
            rig.stop.set()

    app.run(rig.stop, on_tick=on_tick)
    for _ in range(5):  # let the last command reach the plant
        rig.clock.advance(0.001)
    if math.isnan(rig.t_inject):
        why.append(f"no contact within {CONTACT_WAIT_S:g} s ({app.machine.state.name})")
    if row.name == "bus-loss":  # nothing can reach the motor: its own timeout must act
        timeout = app.motor.profile.command_timeout_ms / 1000.0
        for _ in range(int(timeout * 1000) + 50):
            rig.clock.advance(0.001)
    return _judge(rig, row, peak[0], over[0], hot[0], why)


def _detection(rig: Rig, row: Row) -> float | None:
    start = rig.t_inject if math.isnan(rig.detectable_at) else rig.detectable_at
    for ev in rig.app.machine.events:
        if ev.t < rig.t_inject or ev.t < start - 1e-9:
            continue
        hit = (row.fault and ev.faults & row.fault) or (
            not row.fault and ev.to_state is not State.IN_CONTACT
            and ev.to_state is not ev.from_state)
        if hit:
            return ev.t - start
    return None


def _judge(rig: Rig, row: Row, peak: float, over: int, hot: int, why: list[str]) -> Result:
    app, m = rig.app, rig.app.machine
    period = 1.0 / rig.cfg.control.rate_hz
    detected = _detection(rig, row) if (row.fault or row.bound_periods is not None) else None
    periods = None if detected is None else detected / period
    end = rig.state_at_end or m.state
    held = row.holds_too and end is State.IN_CONTACT and not m.faults
    if end is not row.state and not held:
        why.append(f"ended in {end.name}, expected {row.state.name}")
    if row.fault and not m.faults & row.fault and not held:
        why.append(f"{row.fault.name} not latched (latched: {fault_names(m.faults)})")
    if not row.fault and m.faults:
        why.append(f"unexpected trip: {fault_names(m.faults)} ({m.fault_cause})")
    if row.bound_periods is not None:
        if periods is None:
            why.append("not detected")
        elif periods > row.bound_periods + 1e-6:
            why.append(f"detected after {periods:.1f} periods, bound {row.bound_periods:.1f}")
    why.extend(rig.why)
    if over > 1:
        why.append(f"contact force above the {rig.cfg.safety.force_limit_n:g} N limit for "
                   f"{over} ticks")
    if hot:
        why.append(f"{hot} non-zero commands sent in FAULT or STANDBY")
    last = app.motor.last_command_current_a
    final_ok = row.name == "bus-loss" or last == 0.0
    if not final_ok:
        why.append(f"last command {last} A, not zero")
    motor_a = rig.plant.state.current_a
    if abs(motor_a) > 0.05:
        why.append(f"motor still carries {motor_a:.2f} A")
    return Result(row.name, not why, end.name, fault_names(m.faults), periods,
                  None if detected is None else detected * 1000.0, row.bound_periods, peak,
                  over, hot, last, motor_a, why)


def _kill_row(rig: Rig, row: Row, bus_cfg: BusConfig, profile: FirmwareProfile) -> Result:
    """The process vanishes mid-contact (SIGKILL, a kernel panic): no exit path runs.
    The loop is driven tick by tick here so that, at the kill, nothing more is sent;
    then ``qdd safe-stop``'s function runs from a fresh bus (systemd's ExecStopPost),
    or nothing does and the motor's own command timeout must act."""
    app, clock, plant = rig.app, rig.clock, rig.plant
    period = 1.0 / rig.cfg.control.rate_hz
    app.boot()
    t = clock.now()
    while clock.now() < CONTACT_WAIT_S and app.state is not State.IN_CONTACT:
        clock.sleep_until(t := t + period)
        app.cycle(t, period)
    for _ in range(int(0.5 / period)):  # hold for half a second
        clock.sleep_until(t := t + period)
        app.cycle(t, period)
    why: list[str] = []
    held = plant.state.current_a
    if app.state is not State.IN_CONTACT or abs(held) < 0.05:
        why.append(f"not holding force before the kill ({app.state.name}, {held:.2f} A)")
    rig.t_inject = clock.now()  # killed: from here on, nothing of the appliance runs
    zero_at = math.nan

    def advance(dt: float) -> None:
        nonlocal zero_at
        end = clock.now() + dt
        while clock.now() < end - 1e-9:
            clock.advance(min(period, end - clock.now()))
            if math.isnan(zero_at) and abs(plant.state.current_a) < 0.01:
                zero_at = clock.now()

    if row.name == "sigkill-then-safe-stop":
        advance(0.020)  # systemd notices the death and starts ExecStopPost
        safe_stop(bus_cfg, profile, rig.cfg.motor.motor_id, sleep=advance)
    limit_s = (row.bound_periods or 0.0) * period + 0.2
    while math.isnan(zero_at) and clock.now() - rig.t_inject < limit_s:
        advance(period)
    detected = None if math.isnan(zero_at) else zero_at - rig.t_inject
    periods = None if detected is None else detected / period
    if periods is None:
        why.append(f"motor still at {plant.state.current_a:.2f} A after {limit_s:.2f} s")
    elif row.bound_periods is not None and periods > row.bound_periods:
        why.append(f"zero current after {periods:.0f} periods, bound {row.bound_periods:.0f}")
    return Result(row.name, not why, "killed", [], periods,
                  None if detected is None else detected * 1000.0, row.bound_periods,
                  plant.state.contact_n, 0, 0, app.motor.last_command_current_a,
                  plant.state.current_a, why)


def _boot_row(rig: Rig, row: Row) -> Result:
    """A fault present at power-on: the self-test must refuse to arm, naming it."""
    row.inject(rig)
    app, m = rig.app, rig.app.machine
    app.boot()
    why: list[str] = []
    if m.state is not row.state:
        why.append(f"boot ended in {m.state.name}, expected {row.state.name}")
    if row.fault and not m.faults & row.fault:
        why.append(f"{fault_names(int(row.fault))} not latched ({m.fault_cause or 'no cause'})")
    if row.note and row.note not in m.fault_cause:
        why.append(f"the cause does not name {row.note!r}: {m.fault_cause!r}")
    return Result(row.name, not why, m.state.name, fault_names(m.faults), None, None, None,
                  rig.plant.state.contact_n, 0, 0, app.motor.last_command_current_a,
                  rig.plant.state.current_a, why)


def _config_row(cfg: AppConfig, row: Row) -> Result:
    """A configuration past a ceiling is refused naming its key, before any bus opens."""
    setting = row.note
    key = setting.split("=")[0]
    problems = check_config(cfg.source, env={}, overrides=[setting])
    named = [p for p in problems if p.key == key]
    why = [] if named else [f"{setting} was not refused naming {key} (got {problems})"]
    return Result(row.name, not why, "refused" if named else "accepted",
                  [str(p) for p in named], None, None, None, 0.0, 0, 0, None, 0.0, why)


def run_matrix(cfg: AppConfig, profile: FirmwareProfile, *,
               progress: Callable[[int], None] | None = None) -> list[Result]:
    out = []
    for row in rows(cfg, profile):
        out.append(run_row(cfg, profile, row))
        if progress is not None:
            progress(1)
    return out


def table(results: list[Result]) -> str:
    head = (f"{'fault':<26} {'detected':>16} {'bound':>7}  {'state':<10} {'peak F':>7}  "
            f"result")
    lines = [head, "-" * len(head)]
    for r in results:
        det = ("-" if r.detected_periods is None else
               f"{r.detected_periods:6.1f} p {r.detected_ms:5.1f} ms")
        bound = "-" if r.bound_periods is None else f"{r.bound_periods:5.0f} p"
        verdict = "pass" if r.passed else "FAIL: " + "; ".join(r.why)
        lines.append(f"{r.name:<26} {det:>16} {bound:>7}  {r.state:<10} "
                     f"{r.peak_force_n:5.2f} N  {verdict}")
    return "\n".join(lines)


__all__ = ["Result", "Row", "fault_config", "rows", "run_matrix", "run_row", "table"]
