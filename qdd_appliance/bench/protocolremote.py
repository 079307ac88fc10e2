"""``qdd rig protocol --remote``: the protocol against a running appliance, in real time.

The tissue platform is driven on the CAN bus (hardware/platform.py: its own motor id
beside the appliance's; on a sim config a virtual AK80-9), the appliance is commanded
over the link (:class:`LinkedAppliance`: link/station's Operator), and its telemetry is
recorded per trial. A trial: ``set-force`` the target and ``arm``; wait for IN_CONTACT;
let it settle (:attr:`RemoteTiming.settle_s`); play the scenario's platform profile
(breathing: two cycles, 8.2 s, the paper's 8 s trial; sudden: one 20 mm movement),
recording the appliance's latest telemetry every platform period; ``release`` and wait
for STANDBY. The metrics are the FT300's, from the telemetry while the profile played
(time-weighted: a sample counts for the periods it was the latest); there is no true
force off the plant (NaN). A trial that reaches FAULT is recorded as tripped; the
protocol then ends, or (``on_trip = continue``) sends ``reset`` and goes on.

Every exit (the end, an error, Ctrl-C) sends ``release`` and ``disarm`` to the appliance
and leaves the platform at zero current (its driver's ``with`` block).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .. import __version__
from ..app import recording as rec
from ..app.platformrun import (
    LISTEN_S,
    PERIOD_S,
    PositionProfile,
    make_profile,
    platform_on,
    play,
)
from ..app.platformrun import refusals as platform_refusals
from ..clock import Clock
from ..config.app import AppConfig
from ..errors import LinkError, QddError
from ..hardware.driver import refuse_other_commander
from ..hardware.platform import TissuePlatform
from ..link.dialect import qdd as mav2
from ..link.station.operator import Operator
from ..link.station.view import DeviceView, state_name
from .protocol import ProtocolResult, ProtocolSpec, TrialRecord, prepare, protocol_cases, run_groups
from .trial import Case, Metrics, TrialResult

BREATHING_CYCLES = 2  # 2 x 4.11 s: the paper's 8 s trial (two breathing cycles)
QUIET_STATES = ("BOOT", "STANDBY", "FAULT")  # nothing energised: no release to send
COMMAND_ATTEMPTS = 3
HOME_SPEED_MM_S = 10.0  # back home after a profile ended early
AGAIN = (mav2.MAV_RESULT_FAILED, mav2.MAV_RESULT_TEMPORARILY_REJECTED)


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The appliance's latest figures, as its link reports them."""

    state: str  # STANDBY, ARMED, IN_CONTACT, RELEASING, FAULT, ...
    setpoint_n: float
    force_n: float  # the estimate
    force_ft_n: float
    position_mm: float
    current_a: float
    temperature_c: float
    last_event: str = ""


class Remote(Protocol):
    """A running appliance, as the protocol commands and watches it."""

    def command(self, name: str, value: float | None = None) -> str:
        """Send, wait for the final ack: "" when accepted, else what came back."""
        ...

    def view(self) -> Telemetry | None:
        """The latest telemetry (None before any has come)."""
        ...


class LinkedAppliance:
    """:class:`Remote` over zenoh: the Operator's commands, a Monitor's telemetry."""

    def __init__(self, operator: Operator, device: str) -> None:
        self._op, self._device = operator, device
        operator.attach(device)
        self._monitor = operator.monitor([device], history=False)
        self._view = DeviceView(device)

    def command(self, name: str, value: float | None = None) -> str:
        """A command that FAILED (not executed in time: a busy loop) or was
        TEMPORARILY_REJECTED is sent again, up to :data:`COMMAND_ATTEMPTS` times; a
        refusal (DENIED) is the appliance's answer and is not."""
        for _ in range(COMMAND_ATTEMPTS):
            r = self._op.send_command(self._device, name, value)
            if r.accepted or r.result not in AGAIN:
                break
        return "" if r.accepted else f"{name}: {r.outcome} {r.text}".strip()

    def view(self) -> Telemetry | None:
        while (m := self._monitor.get(0.0)) is not None:
            self._view.update(m)
        v = self._view
        if not v.samples:
            return None
        return Telemetry(state_name(v.state), v.setpoint_n, v.force_n, v.force_ft_n,
                         v.position_mm, v.current_a, v.temperature_c, v.last_event)

    def close(self) -> None:
        self._monitor.close()


@dataclass(frozen=True, slots=True)
class RemoteTiming:
    arm_timeout_s: float = 5.0  # arm refused (not ready) for this long: the protocol ends
    arm_retry_s: float = 0.25
    contact_timeout_s: float = 20.0  # arm to IN_CONTACT
    settle_s: float = 1.5  # in contact before the platform moves (the bench's 4 s - 2.5 s)
    standby_timeout_s: float = 5.0  # release to STANDBY
    poll_s: float = 0.01


def scenario_profile(scenario: str) -> PositionProfile:
    """The platform's motion for a scenario: the paper's breathing or sudden movement."""
    return make_profile(scenario, BREATHING_CYCLES if scenario == "breathing" else 1)


@dataclass
class _Log:
    """The trial's telemetry rows (state.csv's columns, on the protocol's clock) and the
    distinct events seen."""

    clock: Clock
    t0: float
    rows: list[tuple[float, Telemetry]] = field(default_factory=list)
    events: list[str] = field(default_factory=list)

    def add(self, view: Telemetry | None) -> Telemetry | None:
        if view is not None:
            self.rows.append((self.clock.now() - self.t0, view))
            if view.last_event and (not self.events or self.events[-1] != view.last_event):
                self.events.append(view.last_event)
        return view

    def write(self, directory: Path) -> int:
        nan = math.nan
        with (directory / rec.STATE_FILE).open("w", newline="", encoding="utf-8") as fh:
            fh.write(",".join(rec.COLUMNS) + "\n")
            for t, v in self.rows:
                fh.write(",".join(rec.format_row((
                    t, v.state, v.setpoint_n, v.force_n, v.force_ft_n, v.position_mm, nan,
                    v.current_a, nan, v.temperature_c))) + "\n")
        (directory / rec.EVENTS_FILE).write_text("".join(f"{e}\n" for e in self.events),
                                                 encoding="utf-8")
        return len(self.rows)


def _wait(remote: Remote, log: _Log, states: tuple[str, ...], timeout_s: float,
          stop: threading.Event, poll_s: float) -> Telemetry | None:
    """Record telemetry until its state is one of ``states`` or FAULT, ``timeout_s`` has
    passed, or ``stop``; the last telemetry."""
    clock = log.clock
    end = clock.now() + timeout_s
    while True:
        v = log.add(remote.view())
        if v is not None and (v.state in states or v.state == "FAULT"):
            return v
        if stop.is_set() or clock.now() >= end:
            return v
        clock.sleep_until(clock.now() + poll_s)


def _require(remote: Remote, name: str, value: float | None = None) -> None:
    refused = remote.command(name, value)
    if refused:
        raise LinkError(f"the appliance did not take {name}: {refused}")


def _arm(remote: Remote, log: _Log, timing: RemoteTiming, stop: threading.Event) -> None:
    """``arm``, again every :attr:`RemoteTiming.arm_retry_s` while refused (an appliance
    that has just started waits for its FT300), until ``arm_timeout_s``: then LinkError
    with the appliance's reason."""
    end = log.clock.now() + timing.arm_timeout_s
    while refused := remote.command("arm"):
        if stop.is_set() or log.clock.now() >= end:
            raise LinkError(f"the appliance did not take arm within "
                            f"{timing.arm_timeout_s:g} s: {refused}")
        _wait(remote, log, (), timing.arm_retry_s, stop, timing.poll_s)


@dataclass
class RemoteRig:
    """What a remote trial runs on: the appliance, the homed platform, the clock."""

    remote: Remote
    platform: TissuePlatform
    clock: Clock
    timing: RemoteTiming = field(default_factory=RemoteTiming)
    profile_of: Callable[[str], PositionProfile] = scenario_profile
    reset_after_trip: bool = False  # on_trip = continue

    def trial(self, case: Case, stop: threading.Event) -> tuple[TrialResult, _Log]:
        remote, timing, log = self.remote, self.timing, _Log(self.clock, self.clock.now())
        if stop.is_set():  # Ctrl-C before this trial began: nothing is armed for it
            return _result(case, [], "stopped by operator", False), log
        _require(remote, "set-force", case.target_n)
        _arm(remote, log, timing, stop)
        v = _wait(remote, log, ("IN_CONTACT",), timing.contact_timeout_s, stop, timing.poll_s)
        if not stop.is_set() and (v is None or v.state not in ("IN_CONTACT", "FAULT")):
            raise LinkError(f"no contact within {timing.contact_timeout_s:g} s of arming "
                            f"(state {v.state if v else 'unknown'})")
        if v is not None and v.state == "IN_CONTACT":
            v = _wait(remote, log, (), timing.settle_s, stop, timing.poll_s)
        start = len(log.rows)
        if v is not None and v.state == "IN_CONTACT" and not stop.is_set():
            def each(_: float) -> bool:
                seen = log.add(remote.view())
                return not (stop.is_set() or (seen is not None and seen.state == "FAULT"))

            _, early = play(self.platform, self.profile_of(case.scenario), self.clock,
                            stop=stop, each=each)
            if early and not stop.is_set():
                self.return_home()
        window = log.rows[start:]
        tripped = any(row.state == "FAULT" for _, row in log.rows)
        if not tripped:
            _require(remote, "release")
            _wait(remote, log, ("STANDBY",), timing.standby_timeout_s, stop, timing.poll_s)
        reason = ("stopped by operator" if stop.is_set() else
                  f"tripped: {log.events[-1] if log.events else 'FAULT'}" if tripped else
                  "duration reached")
        return _result(case, window, reason, tripped), log

    def return_home(self) -> None:
        """After a profile that ended early (a trip), back home at HOME_SPEED_MM_S, so
        that the next trial's profile starts where the platform stands (its first command
        would otherwise jump there under the probe). The appliance is in FAULT meanwhile,
        at zero current."""
        x0 = self.platform.target_mm or 0.0
        duration = max(abs(x0) / HOME_SPEED_MM_S, PERIOD_S)
        play(self.platform, PositionProfile(
            "home", duration, 1, lambda t: x0 * (1.0 - min(t / duration, 1.0))), self.clock)
        self.platform.move_to(0.0)  # play's last period commands one step short of it


def _result(case: Case, window: list[tuple[float, Telemetry]], reason: str,
            tripped: bool) -> TrialResult:
    t = np.array([t for t, _ in window])
    ft = np.array([v.force_ft_n for _, v in window])
    est = np.array([v.force_n for _, v in window])
    finite = np.isfinite(ft)
    none = np.zeros(0)
    return TrialResult(case=case, t=t, true_force=none, estimate=est, ft_t=t[finite],
                       ft_force=ft[finite], exit_reason=reason,
                       true=Metrics.of(none, case.target_n),
                       measured=Metrics.of(ft[finite], case.target_n),
                       estimator_rmse_n=math.nan, tripped=tripped)


def remote_refusals(cfg: AppConfig, spec: ProtocolSpec, groups: list[list[Case]],
                    profile_of: Callable[[str], PositionProfile]) -> list[str]:
    """Every reason the remote protocol may not start (nothing moves before it)."""
    out = []
    if spec.role != "default":
        out.append(f"--role {spec.role}: a running appliance runs its own controller "
                   f"(control.controller = {cfg.control.controller!r}): --role default")
    if not cfg.sim.enabled and not cfg.platform.enabled:
        out.append("platform.enabled: must be true to drive the platform on the device")
    top = cfg.safety.setpoint_max_n()
    for cases in groups:
        if cases[0].target_n > top:
            out.append(f"--targets: {cases[0].target_n:g} N is above the force limit less "
                       f"its margin ({top:g} N: safety.force_limit_n)")
    for scenario in spec.scenarios:
        out += [f"platform ({scenario}): {r}"
                for r in platform_refusals(profile_of(scenario), cfg.platform.settings)]
    return out


def run_remote_protocol(cfg: AppConfig, spec: ProtocolSpec, out: Path,
                        open_remote: Callable[[], AbstractContextManager[Remote]], *,
                        overwrite: bool = False, stop: threading.Event | None = None,
                        progress: Callable[[int], None] | None = None,
                        timing: RemoteTiming | None = None, lockstep: bool = False,
                        profile_of: Callable[[str], PositionProfile] = scenario_profile,
                        say: Callable[[str], None] = lambda _: None) -> ProtocolResult:
    """Every trial against the appliance ``open_remote`` reaches; ConfigError (nothing
    moved) on a refusal. ``lockstep``: a sim config's virtual platform in simulated time
    (tests, with a remote on the same clock)."""
    groups = protocol_cases(cfg, spec)
    prepare(groups, remote_refusals(cfg, spec, groups, profile_of), out, overwrite=overwrite)
    halt = stop or threading.Event()
    with open_remote() as remote, platform_on(cfg, lockstep=lockstep) as (platform, clock):
        rig = RemoteRig(remote, platform, clock, timing or RemoteTiming(), profile_of,
                        reset_after_trip=spec.on_trip == "continue")
        try:
            refuse_other_commander(platform.motor, clock, listen_s=LISTEN_S, period_s=0.01)
            platform.home_configured()
            return run_groups(groups, spec, out, lambda case, d, s: _recorded(
                cfg, rig, case, d, s), stop=halt, progress=progress)
        finally:
            try:
                platform.close()  # zero current first: the platform stops moving the tissue
            finally:
                result_missed = _safe_end(remote)
                if result_missed:
                    say("rig protocol: not acknowledged at the end: " + "; ".join(result_missed))


def _safe_end(remote: Remote) -> list[str]:
    """Release (unless the appliance says it is de-energised already) and disarm, each
    tried; what did not go through (an unreachable appliance: its link-loss policy acts,
    docs/safety.md)."""
    missed = []
    try:
        view = remote.view()
    except QddError:
        view = None
    quiet = view is not None and view.state in QUIET_STATES
    for name in ("disarm",) if quiet else ("release", "disarm"):
        try:
            refused = remote.command(name)
        except QddError as exc:
            refused = f"{name}: {exc}"
        if refused:
            missed.append(refused)
    return missed


def _recorded(cfg: AppConfig, rig: RemoteRig, case: Case, directory: Path,
              stop: threading.Event) -> tuple[TrialResult, TrialRecord]:
    started = time.time()
    trial, log = rig.trial(case, stop)
    rows = log.write(directory)
    rec.copy_config(directory, cfg.source)
    if trial.tripped and rig.reset_after_trip and not stop.is_set():
        rig.remote.command("reset")  # the FAULT latched: the next trial arms after it
    rec.write_meta(directory, _meta(cfg, case, trial, rows, started, len(log.events)))
    return trial, TrialRecord(
        str(directory), case.scenario, case.target_n, case.seed, cfg.control.controller,
        cfg.control.feedback, cfg.control.rate_hz, trial.exit_reason, trial.tripped, rows,
        asdict(trial.true), asdict(trial.measured))


def _meta(cfg: AppConfig, case: Case, trial: TrialResult, rows: int, started: float,
          events: int) -> dict[str, Any]:
    return {
        "format": rec.FORMAT, "qdd_version": __version__,
        "command": "qdd rig protocol --remote", "started_unix": started,
        "clock": "monotonic (the protocol's; telemetry as received)", "config": cfg.source,
        "overrides": list(cfg.overrides), "device": cfg.link.session.device,
        "force_n": case.target_n, "controller": cfg.control.controller,
        "feedback": cfg.control.feedback, "scenario": case.scenario, "seed": case.seed,
        "plant": "the running appliance (telemetry over the link)",
        "state_file": rec.STATE_FILE, "events_file": rec.EVENTS_FILE, "events": events,
        "can_log": None, "rows": rows, "exit_reason": trial.exit_reason,
        "exit_code": 1 if trial.tripped else 0, "tripped": trial.tripped,
        "metrics": {"measured": asdict(trial.measured)},
    }


@contextlib.contextmanager
def linked(operator: Operator, device: str) -> Iterator[LinkedAppliance]:
    """The appliance ``device`` through ``operator``, its monitor closed at the end."""
    appliance = LinkedAppliance(operator, device)
    try:
        yield appliance
    finally:
        appliance.close()


__all__ = ["BREATHING_CYCLES", "LinkedAppliance", "Remote", "RemoteRig", "RemoteTiming",
           "Telemetry", "linked", "remote_refusals", "run_remote_protocol",
           "scenario_profile"]
