"""One force-tracking trial on the virtual plant, in lockstep.

The appliance approaches, makes contact, settles, and then the surface moves. The
metrics come from two signals: the plant's true contact force at every control
tick, which is what the patient feels, and the FT300 samples, which is how the
paper measured. Neither the estimator nor the controller sees the plant's
parameters.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import can
import numpy as np

from ..app.rig import lockstep_rig
from ..app.runner import Observer
from ..appliance.core import ForceSource, NoForceSensor
from ..appliance.wiring import build_controller, build_estimator, nominal_model
from ..clock import Clock
from ..config.app import AppConfig
from ..config.schema import Controller, Feedback
from ..hardware.forcesample import ForceSample
from ..hardware.tapbus import TappedBus
from ..plant.arm import ArmRig
from ..plant.disturbance import BackScan, Breathing, Disturbance, NoMotion, Sudden
from ..plant.params import PlantParams
from ..plant.sim import VirtualPlant
from ..plant.tissue import Tissue
from ..protocol.profiles import FirmwareProfile
from ..safety.states import State

MOTION_START_S = 4.0  # contact is made by ~2.5 s; 1.5 s to settle
TRIAL_S = 8.0  # paper: 8 s trials (two breathing cycles)
SUDDEN_WINDOW_S = 3.0


ROLES = ("paper", "arm-pid", "arm-admittance", "default", "sensorless")


@dataclass(frozen=True, slots=True)
class Case:
    scenario: str  # breathing | sudden | static | scan
    target_n: float
    controller: Controller | Literal["arm"]  # arm: the arm-only rig, no end-effector
    feedback: Feedback = "fused"  # fused | sensorless (the paper's PID always reads the FT300)
    rate_hz: float = 1000.0
    seed: int = 1
    params: PlantParams = field(default_factory=PlantParams)
    label: str = ""
    gains: tuple[float, float, float] | None = None  # override (kp, ki, kd)
    role: str = ""  # paper | arm-pid | arm-admittance | default | sensorless
    tissue: str = "porcine"
    speed_m_s: float = 0.0  # the scan's path speed (0 in the other scenarios)

    @property
    def name(self) -> str:
        if self.controller == "arm":
            return self.role
        return self.label or (self.controller if self.feedback == "fused"
                              else f"{self.controller}-{self.feedback}")


@dataclass(frozen=True, slots=True)
class Metrics:
    mean_n: float
    rmse_n: float
    pct_over_150: float
    min_n: float
    max_n: float
    std_n: float = math.nan  # the spread about its own mean (a static row: the noise)

    @staticmethod
    def of(force: np.ndarray, target: float) -> Metrics:
        if force.size == 0:
            return Metrics(math.nan, math.nan, math.nan, math.nan, math.nan)
        return Metrics(float(force.mean()), float(np.sqrt(np.mean((force - target) ** 2))),
                       float(100.0 * np.mean(force > 1.5 * target)), float(force.min()),
                       float(force.max()), float(force.std()))


@dataclass(slots=True)
class TrialResult:
    case: Case
    t: np.ndarray  # control ticks in the window
    true_force: np.ndarray
    estimate: np.ndarray  # estimator contact force at the same ticks
    ft_t: np.ndarray
    ft_force: np.ndarray
    exit_reason: str
    true: Metrics
    measured: Metrics
    estimator_rmse_n: float
    tripped: bool = False  # the trial ended in FAULT
    #: the plant's end stops in the window: (s in contact, deepest penetration in m)
    endstop: tuple[float, float] = (0.0, 0.0)
    travel_used: tuple[float, float] = (math.nan, math.nan)  # the probe's (min, max) x, m
    centring_requests: int = 0  # the centring requests the simulated arm took


@dataclass(frozen=True)
class Watch:
    """What a caller adds to a lockstep trial without changing its physics (``qdd rig
    protocol``'s recording): ``observers`` on the appliance (attach, on_tick every tick,
    flush at the end), CAN ``taps`` fed from a tap on the motor's bus (drained at the
    end), ``on_plant`` given the plant (the true force), and ``stop`` (Ctrl-C: the trial
    fades out at zero current)."""

    observers: Sequence[Observer] = ()
    taps: Sequence[can.Listener] = ()
    on_plant: Callable[[VirtualPlant], None] | None = None
    stop: threading.Event = field(default_factory=threading.Event)


def paper_config(cfg: AppConfig, case: Case) -> AppConfig:
    kp, ki, kd = case.gains if case.gains is not None else (None, None, None)
    controller = case.controller
    assert controller != "arm", "the arm-only rig has no appliance config"
    c = replace(cfg.control, controller=controller, feedback=case.feedback,
                force_n=case.target_n, rate_hz=case.rate_hz,
                auto_arm=True, kp=kp, ki=ki, kd=kd)
    # the paper's protocol runs at the hardware's limits: 15 N under full breathing takes
    # the probe to within ~1 mm of the outer end stop, so the force limit sits at its
    # ceiling and the soft travel is not watched (above 15 N the belt slips, and the
    # encoder's idea of the probe drifts past the rail's end). The stopping bound's tissue
    # assumption is relaxed to its floor: the bench measures the controllers' own overshoot (the
    # paper's gains at 15 N overshoot on contact, moving out at ~0.1 m/s at 17 N, and the
    # guard would trip them); the fault matrix (docs/safety.md) measures the guard.
    safety = replace(cfg.safety, force_limit_n=19.99, travel_max_m=1.0,
                     tissue_stiffness_max_n_per_m=100.0)
    return replace(cfg, control=c, safety=safety)


def disturbance_of(case: Case) -> Disturbance:
    """The surface motion of ``case``'s scenario (plant time -> displacement, m)."""
    if case.scenario == "breathing":
        return Breathing(start_s=MOTION_START_S)
    if case.scenario == "sudden":
        return Sudden(start_s=MOTION_START_S + 1.0)
    if case.scenario == "scan":
        return BackScan(speed_m_s=case.speed_m_s, start_s=MOTION_START_S,
                        breathing=Breathing(start_s=MOTION_START_S))
    return NoMotion()


def window_s(case: Case) -> float:
    """How long the measured window lasts after the motion starts."""
    if case.scenario == "sudden":
        return SUDDEN_WINDOW_S
    if case.scenario == "scan":
        return BackScan(speed_m_s=case.speed_m_s).duration_s
    return TRIAL_S


class _Recorded:
    """A force source that keeps (t_measured, force) of every sample it hands on."""

    def __init__(self, source: ForceSource, into: list[tuple[float, float]]) -> None:
        self._source, self._into = source, into

    def poll(self) -> list[ForceSample]:
        samples = self._source.poll()
        self._into.extend((s.t_measured, s.force_n) for s in samples)
        return samples


def placed(params: PlantParams, target_n: float) -> PlantParams:
    """The arm places the end-effector so that the probe, holding ``target_n`` on relaxed
    tissue, sits at mid-travel: breathing (+/- 9.9 mm) then fits inside the 52 mm rail at
    every target, as it did on the paper's rig (its 15 N row holds the mean)."""
    tissue = Tissue(params)
    lo, hi = 0.0, params.travel_m
    relaxed = 1.0 - params.tissue_relax_fraction
    for _ in range(60):  # bisect the relaxed indentation that carries the target
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if relaxed * tissue.elastic(mid) < target_n else (lo, mid)
    return replace(params, surface_m=max(0.004, params.travel_m / 2 - lo))


def run_arm_trial(case: Case) -> TrialResult:
    """The arm-only baseline: a rigid tool on the position-controlled arm (no appliance)."""
    law = "admittance" if case.role == "arm-admittance" else "pid"
    t0, t1 = MOTION_START_S, MOTION_START_S + window_s(case)
    rig = ArmRig(case.params, disturbance_of(case), target_n=case.target_n, law=law,
                 sudden=case.scenario == "sudden", seed=case.seed)
    run = rig.run(t1, (t0, t1))
    finite = np.isfinite(run.ft_force)
    return TrialResult(
        case=case, t=run.t, true_force=run.true_force,
        estimate=np.full(run.t.shape, math.nan), ft_t=run.ft_t, ft_force=run.ft_force,
        exit_reason="duration reached", true=Metrics.of(run.true_force, case.target_n),
        measured=Metrics.of(run.ft_force[finite], case.target_n), estimator_rmse_n=math.nan)


def _tap(taps: list[TappedBus]) -> Callable[[can.BusABC, Clock], can.BusABC]:
    """Wraps the motor's end of the channel in a tap (kept in ``taps``)."""
    def wrap(bus: can.BusABC, clock: Clock) -> can.BusABC:
        taps.append(TappedBus(bus, clock.now))
        return taps[-1]
    return wrap


def _unwatch(watch: Watch, taps: list[TappedBus]) -> None:
    """The trial is over: the observers flushed, the tapped frames handed on."""
    try:
        for obs in watch.observers:
            obs.flush()
    finally:
        for tap in taps:
            tap.drain(watch.taps)
            tap.shutdown()


def run_trial(cfg: AppConfig, profile: FirmwareProfile, case: Case,
              watch: Watch | None = None) -> TrialResult:
    """One trial; ``watch`` (not for the arm-only rig) sees it without changing it."""
    if case.controller == "arm":
        return run_arm_trial(case)
    cfg = paper_config(cfg, case)
    watch = watch or Watch()
    taps: list[TappedBus] = []
    rig = lockstep_rig(profile, cfg.motor.motor_id, lambda bus: VirtualPlant(
        bus, profile, motor_id=cfg.motor.motor_id, params=placed(case.params, case.target_n),
        disturbance=disturbance_of(case), seed=case.seed), prefix="bench",
        host=_tap(taps) if watch.taps else None)
    plant = rig.plant
    if watch.on_plant is not None:
        watch.on_plant(plant)
    try:
        model = nominal_model(cfg, profile)
        ctrl = build_controller(cfg, model, sudden=case.scenario == "sudden")
        ft: list[tuple[float, float]] = []
        sensor: ForceSource = plant.ft300 if (case.feedback == "fused"
                                              or case.controller == "paper") else NoForceSensor()
        app = rig.appliance(cfg, _Recorded(sensor, ft), controller=ctrl,
                            estimator=build_estimator(cfg, model, profile), model=model)
        t0, t1 = MOTION_START_S, MOTION_START_S + window_s(case)
        rows: list[tuple[float, float, float]] = []
        for obs in watch.observers:
            obs.attach(app)
        ticks = [obs.on_tick for obs in watch.observers]
        stops = _EndStops(plant.params.travel_m)

        def record(t: float) -> None:
            if t0 <= t < t1:  # not the stop's fade-out after the window
                est, st = app.estimate, plant.state
                rows.append((t, st.contact_n, est.force_n if est else math.nan))
                stops.see(st.x)
            for tick in ticks:
                tick(t)

        reason = app.run(watch.stop, duration_s=t1, on_tick=record)
        tripped = app.state is State.FAULT
    finally:
        try:
            _unwatch(watch, taps)
        finally:
            rig.close()
    requests = plant.arm.requests if plant.arm is not None else 0
    return _result(case, rows, ft, (t0, t1), reason, tripped, stops, requests)


class _EndStops:
    """The probe's excursions in the window: ticks beyond either end of the rail, the
    deepest penetration into a stop (m), and the travel used (min, max x)."""

    def __init__(self, travel_m: float) -> None:
        self.travel = travel_m
        self.ticks, self.deepest, self.lo, self.hi = 0, 0.0, math.inf, -math.inf

    def see(self, x: float) -> None:
        self.lo, self.hi = min(self.lo, x), max(self.hi, x)
        if x < 0.0 or x > self.travel:
            self.ticks += 1
            self.deepest = max(self.deepest, -x if x < 0.0 else x - self.travel)


def _result(case: Case, rows: list[tuple[float, float, float]], ft: list[tuple[float, float]],
            window: tuple[float, float], reason: str, tripped: bool, stops: _EndStops,
            requests: int) -> TrialResult:
    """The trial's metrics: ``rows`` (t, true force, estimate) in the window, and the
    FT300 samples ``ft`` (t, force) of the whole run, of which those in the window."""
    t0, t1 = window
    arr = np.array(rows) if rows else np.zeros((0, 3))
    fta = np.array(ft) if ft else np.zeros((0, 2))
    sel = (fta[:, 0] >= t0) & (fta[:, 0] < t1) if fta.size else np.zeros(0, bool)
    ft_t, ft_f = (fta[sel, 0], fta[sel, 1]) if fta.size else (np.zeros(0), np.zeros(0))
    finite = np.isfinite(ft_f)
    est_err = arr[:, 2] - arr[:, 1]
    return TrialResult(
        case=case, t=arr[:, 0], true_force=arr[:, 1], estimate=arr[:, 2],
        ft_t=ft_t, ft_force=ft_f, exit_reason=reason,
        true=Metrics.of(arr[:, 1], case.target_n),
        measured=Metrics.of(ft_f[finite], case.target_n),
        estimator_rmse_n=float(np.sqrt(np.nanmean(est_err ** 2))) if arr.size else math.nan,
        tripped=tripped,
        endstop=(stops.ticks * (t1 - t0) / max(len(rows), 1), stops.deepest),
        travel_used=(stops.lo, stops.hi), centring_requests=requests)
