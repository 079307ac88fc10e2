"""``qdd rig protocol``: the paper's whole protocol, one recording per trial.

Each target of each scenario (breathing at 2.5, 5, 10 and 15 N; the sudden 20 mm
movement at 5 N), n trials (seeds 1..n, the paper's n = 3), one controller role
(bench force's: ``default``, ``paper`` or ``sensorless``; the arm-only baselines have
no appliance to record). On the virtual plant each trial is :func:`run_trial`'s, the
same case as ``qdd bench force`` builds (:func:`~.force.plan`), so the numbers are its
numbers for the same seeds; a :class:`~.trial.Watch` records it on the way: the
recorder's ``state.csv`` (with the plant's true force, ``force_true_n``), the CAN log on
the trial's clock, the events and ``meta.json``, into ``OUT/<scenario>-<target>N-trial<seed>``,
which ``qdd plot`` opens. The summary (protocoltable.py) is the paper's table: per
target, mean and RMSE over the trials, the FT300's (as the paper measured) and the true.

Against a running appliance in real time (the platform on the CAN bus, the appliance
commanded over the link): protocolremote.py, through the same loop (:func:`run_groups`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..app import recording as rec
from ..app.recording import EVENTS_FILE, STATE_FILE, StateRecorder, can_log_name
from ..app.runner import EventLog, make_logger
from ..config.app import AppConfig
from ..errors import ConfigError
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile
from .force import TARGETS, CaseSummary, plan, summarise
from .trial import MOTION_START_S, Case, TrialResult, Watch, paper_config, run_trial, window_s

SCENARIOS = ("breathing", "sudden")
#: bench force's roles that run the appliance (the arm-only rig has none to record)
ROLES = ("default", "paper", "sensorless")
ON_TRIP = ("stop", "continue")
PAPER_TRIALS = 3  # n = 3 per target (paper-facts.md)
CAN_FORMAT = "asc"
LOCKSTEP_CHUNK = 1000  # rows the recorder writes at a time in lockstep


@dataclass(frozen=True, slots=True)
class ProtocolSpec:
    """What one run does: scenarios, breathing targets (the sudden movement is at 5 N),
    trials per target, the controller role, the tissue, and what a trip does."""

    scenarios: tuple[str, ...] = SCENARIOS
    targets: tuple[float, ...] = TARGETS
    trials: int = PAPER_TRIALS
    role: str = "default"
    tissue: str = "porcine"
    on_trip: str = "stop"


@dataclass(frozen=True, slots=True)
class TrialRecord:
    """One trial as recorded: where, what ran, how it ended, and its metrics."""

    directory: str
    scenario: str
    target_n: float
    seed: int
    controller: str
    feedback: str
    rate_hz: float
    exit_reason: str
    tripped: bool
    rows: int
    true: dict[str, float]
    measured: dict[str, float]


@dataclass(slots=True)
class ProtocolResult:
    spec: ProtocolSpec
    out_dir: str
    trials: list[TrialRecord] = field(default_factory=list)
    cases: list[CaseSummary] = field(default_factory=list)
    stopped: str = ""  # why it ended before its last trial ("" when it ran them all)

    @property
    def tripped(self) -> bool:
        return any(t.tripped for t in self.trials)

    def as_json(self) -> dict[str, Any]:
        return {"spec": asdict(self.spec), "out_dir": self.out_dir, "stopped": self.stopped,
                "tripped": self.tripped, "cases": [c.as_json() for c in self.cases],
                "trials": [asdict(t) for t in self.trials]}


def protocol_cases(cfg: AppConfig, spec: ProtocolSpec) -> list[list[Case]]:
    """The trials of every (scenario, target), built as bench force builds them."""
    if spec.role not in ROLES:
        raise ConfigError(f"unknown role {spec.role!r}; the roles: {', '.join(ROLES)}",
                          key="--role")
    out = []
    for scenario in spec.scenarios:
        if scenario not in SCENARIOS:
            raise ConfigError(f"unknown scenario {scenario!r}; the scenarios: "
                              + ", ".join(SCENARIOS), key="--scenario")
        for _, cases in plan(cfg, scenario=scenario, trials=spec.trials, perturb=False,
                             params=cfg.sim.params, tissue=spec.tissue,
                             targets=spec.targets):
            if cases[0].role == spec.role:
                out.append(cases)
    return out


def refusals(cfg: AppConfig, groups: list[list[Case]]) -> list[str]:
    """Every reason the protocol may not run on the virtual plant (empty: it may): every
    target within the trial's force limit less its margin."""
    out = []
    if not cfg.sim.enabled:
        out.append("sim.enabled: false: lockstep needs the virtual plant (against a running "
                   "appliance: --remote)")
    for cases in groups:
        case = cases[0]
        top = paper_config(cfg, case).safety.setpoint_max_n()
        if case.target_n > top:
            out.append(f"--targets: {case.target_n:g} N is above the force limit less its "
                       f"margin ({top:g} N)")
    return out


def trial_name(case: Case) -> str:
    return f"{case.scenario}-{case.target_n:g}N-trial{case.seed}"


#: one trial, recorded into its directory (prepared), stopped early by the event
RunOne = Callable[[Case, Path, threading.Event], tuple[TrialResult, TrialRecord]]


def prepare(groups: list[list[Case]], reasons: list[str], out: Path, *,
            overwrite: bool) -> None:
    """Refuse (nothing ran) on any reason, or on a directory that cannot be written or
    holds a recording already (without ``overwrite``): every one checked before a trial."""
    if reasons:
        raise ConfigError("protocol refused (nothing ran): " + "; ".join(reasons))
    for cases in groups:
        for case in cases:
            rec.prepare_dir(out / trial_name(case), overwrite=overwrite)


def run_protocol(cfg: AppConfig, profile: FirmwareProfile, spec: ProtocolSpec, out: Path, *,
                 overwrite: bool = False, stop: threading.Event | None = None,
                 progress: Callable[[int], None] | None = None) -> ProtocolResult:
    """Every trial on the virtual plant, recorded, then the summary rows. Raises
    ConfigError (nothing ran) on a refusal or a recording directory that cannot be
    written."""
    groups = protocol_cases(cfg, spec)
    prepare(groups, refusals(cfg, groups), out, overwrite=overwrite)
    return run_groups(groups, spec, out, lambda case, directory, halt: record_trial(
        cfg, profile, case, directory, halt), stop=stop or threading.Event(),
        progress=progress)


def run_groups(groups: list[list[Case]], spec: ProtocolSpec, out: Path, run_one: RunOne, *,
               stop: threading.Event, progress: Callable[[int], None] | None
               ) -> ProtocolResult:
    """The trials in order, a summary row per group; ends after a trip (``spec.on_trip``
    = stop) or when ``stop`` is set."""
    result = ProtocolResult(spec, str(out))
    for cases in groups:
        results: list[TrialResult] = []
        for case in cases:
            trial, record = run_one(case, out / trial_name(case), stop)
            results.append(trial)
            result.trials.append(record)
            if progress is not None:
                progress(1)
            if stop.is_set():
                result.stopped = "stopped by operator"
            elif record.tripped and spec.on_trip == "stop":
                result.stopped = f"{trial_name(case)} tripped: {record.exit_reason}"
            if result.stopped:
                break
        result.cases.append(summarise(results, "nominal"))
        if result.stopped:
            break
    return result


def record_trial(cfg: AppConfig, profile: FirmwareProfile, case: Case, directory: Path,
                 stop: threading.Event) -> tuple[TrialResult, TrialRecord]:
    """One trial, recorded into ``directory`` (prepared): state.csv, the CAN log,
    events.log, meta.json and the config."""
    rec.copy_config(directory, cfg.source)
    recorder = StateRecorder(directory / STATE_FILE, chunk=LOCKSTEP_CHUNK, true_force=True)
    lines: list[str] = []
    logger = make_logger(directory / can_log_name(CAN_FORMAT))

    def on_plant(plant: VirtualPlant) -> None:
        recorder.truth = lambda: plant.state.contact_n

    started = time.time()
    try:
        trial = run_trial(cfg, profile, case, Watch(
            observers=[recorder, EventLog(lines.append)],
            taps=[logger], on_plant=on_plant, stop=stop))
    finally:
        recorder.close()
        logger.stop()
        (directory / EVENTS_FILE).write_text("".join(f"{x}\n" for x in lines),
                                             encoding="utf-8")
    record = TrialRecord(
        str(directory), case.scenario, case.target_n, case.seed, case.name, case.feedback,
        case.rate_hz, trial.exit_reason, trial.tripped, recorder.written,
        asdict(trial.true), asdict(trial.measured))
    rec.write_meta(directory, _meta(cfg, profile, case, trial, recorder, started,
                                events=len(lines)))
    return trial, record


def _meta(cfg: AppConfig, profile: FirmwareProfile, case: Case, trial: TrialResult,
          recorder: StateRecorder, started: float, *, events: int) -> dict[str, Any]:
    run_cfg = paper_config(cfg, case)
    return {
        "format": rec.FORMAT, "qdd_version": __version__, "command": "qdd rig protocol",
        "started_unix": started, "first_row_unix": recorder.t0_unix,
        "clock": "simulated (lockstep)", "config": cfg.source,
        "overrides": list(cfg.overrides), "profile": profile.name,
        "motor_id": cfg.motor.motor_id, "rate_hz": case.rate_hz, "force_n": case.target_n,
        "controller": case.name, "feedback": case.feedback, "role": case.role,
        "scenario": case.scenario, "tissue": case.tissue, "seed": case.seed,
        "plant": "virtual (qdd bench force's trial: placed at mid-travel for the target)",
        "force_limit_n": run_cfg.safety.force_limit_n,
        "window_s": [MOTION_START_S, MOTION_START_S + window_s(case)],
        "state_file": STATE_FILE, "can_log": can_log_name(CAN_FORMAT),
        "events_file": EVENTS_FILE, "events": events,
        "rows": recorder.written, "rows_dropped": recorder.dropped,
        "exit_reason": trial.exit_reason, "exit_code": 1 if trial.tripped else 0,
        "tripped": trial.tripped,
        "metrics": {"true": asdict(trial.true), "measured": asdict(trial.measured)},
    }


__all__ = ["ON_TRIP", "PAPER_TRIALS", "ROLES", "SCENARIOS", "ProtocolResult",
           "ProtocolSpec", "RunOne", "TrialRecord", "prepare", "protocol_cases",
           "record_trial", "refusals", "run_groups", "run_protocol", "trial_name"]
