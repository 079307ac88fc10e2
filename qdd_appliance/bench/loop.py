"""``qdd bench loop``: the real-time loop at 1 kHz against the virtual plant.

Measures what the loop achieves on this machine in real time: rate, missed
deadlines, period jitter, the control path's compute time per cycle, CAN traffic
and bus load. The numbers are wall-clock measurements, so they belong to a
benchmark, never to a test.

The plant runs where :attr:`LoopOptions.plant` says:

- ``"process"`` (the default): in a child process on an
  :class:`~qdd_appliance.plant.ipcbus.IpcBus`, so the loop's process holds only
  the appliance, as on the Pi, where the plant is the motor on the CAN bus. By
  default the loop is pinned to the last CPU and the plant to the others, as the
  Pi's unit pins the loop to core 3 (else the scheduler likes to wake the plant on
  the loop's CPU, right after each command);
- ``"thread"``: in a thread of the loop's own process on python-can's ``virtual``
  bus, sharing its GIL (the first version of this benchmark).
"""

from __future__ import annotations

import os
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import can
import numpy as np

from ..app.rig import appliance_on
from ..app.rtsched import LOOP_PRIORITY, PLANT_PRIORITY, on_cpus, realtime_priority, split_cpus
from ..appliance.core import TICK_SECTIONS, Appliance, ForceSource
from ..appliance.ratechoice import bare_loop_ns
from ..clock import MonotonicClock
from ..config.app import AppConfig
from ..hardware.bus import open_bus
from ..plant.process import PlantProcess
from ..plant.sim import RealtimePlantThread
from ..plant.simulation import make_plant
from ..protocol.profiles import FirmwareProfile
from ..safety.states import State

#: Bits on the wire for one extended 8-byte data frame at worst-case stuffing
#: (CAN 2.0B: 67 + 64 data bits, one stuff bit per 4 of the 98 stuffable).
EXTENDED_FRAME_BITS = 160
STANDARD_FRAME_BITS = 135
#: the control path's p99 target, in iterations of a bare ``s += i*i`` loop measured in the
#: same run (150 us on a typical x86 core at 100 ns per iteration)
COMPUTE_BUDGET_ITERATIONS = 1500

PlantMode = Literal["process", "thread"]
PLANT_MODES: tuple[PlantMode, ...] = ("process", "thread")


@dataclass(frozen=True, slots=True)
class LoopOptions:
    seconds: float = 30.0
    realtime: bool = False  # SCHED_FIFO for the control loop's thread
    plant: PlantMode = "process"
    pin: bool = True  # process: the loop on the last CPU, the plant on the others
    plant_realtime: bool = False  # process: SCHED_FIFO (below the loop) for the plant
    stop: threading.Event | None = None  # set it to end the run early (Ctrl-C)


class _Ticks:
    """Each tick's start, its critical path (tick start to command sent), its compute
    time (to the end of the deferred work) and its sections (the appliance's
    :attr:`~.Appliance.marks`; the observers' from the previous tick, whose end is marked
    after this callback has run)."""

    def __init__(self, n: int) -> None:
        self.starts = np.zeros(n)
        self.compute = np.zeros(n)
        self.critical = np.zeros(n)
        self.sections = np.zeros((n, len(TICK_SECTIONS)))
        self.count = 0
        self.marks: list[float] | None = None
        self._last_done = 0.0

    def __call__(self, t: float) -> None:
        k = self.count
        if k < len(self.starts):
            m = self.marks
            self.starts[k] = t
            if m is not None:
                row = self.sections[k]
                row[0], row[1], row[2], row[3], row[4] = (
                    m[1] - m[0], m[2] - m[1], m[3] - m[2], m[4] - m[3], m[5] - m[4])
                if k:  # the last tick's observers: its end is marked after this call
                    self.sections[k - 1, 5] = m[6] - self._last_done
                self._last_done = m[5]
                self.critical[k] = m[4] - m[0]
                self.compute[k] = m[5] - m[0]
            else:
                self.compute[k] = time.monotonic() - t
            self.count = k + 1


@dataclass(slots=True)
class _Run:
    app: Appliance
    reason: str
    wall_s: float
    scheduler: str
    frames: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def _run_appliance(cfg: AppConfig, profile: FirmwareProfile, bus: can.BusABC,
                   force: ForceSource, opts: LoopOptions, ticks: _Ticks,
                   side_cpus: set[int] | None = None) -> _Run:
    """The appliance's loop on this thread (SCHED_FIFO first, if asked and allowed).
    With ``[link] enabled``, the remote link runs too, as under ``qdd run``: its threads
    start on ``side_cpus`` (off the loop's CPU, like the plant)."""
    clock = MonotonicClock()
    app = appliance_on(cfg, profile, bus, clock, force)
    ticks.marks = app.marks
    on_tick: Callable[[float], None] = ticks
    link = None
    if cfg.link.enabled:
        from ..link.service import LinkService  # zenoh only when asked for

        link = LinkService(cfg.link.session, cfg.link.service)
        with on_cpus(side_cpus):
            link.attach(app)
        service = link

        def on_tick(t: float) -> None:
            ticks(t)
            service.on_tick(t)

    scheduler = "default scheduler"
    # only the control loop asks for SCHED_FIFO, as on the Pi (where the plant is the
    # real motor); the plant, started before, keeps the default scheduler
    if opts.realtime and realtime_priority(LOOP_PRIORITY):
        scheduler = f"SCHED_FIFO {LOOP_PRIORITY} (control loop only)"
    t0 = time.monotonic()
    try:
        reason = app.run(opts.stop or threading.Event(), duration_s=opts.seconds,
                         on_tick=on_tick)
    finally:
        if link is not None:
            stats = link.stats()
            link.close()
    run = _Run(app, reason, time.monotonic() - t0, scheduler)
    if link is not None:
        run.extra["link"] = {"probe_rate_hz": cfg.link.service.probe_rate_hz,
                             "stats": str(stats)}
    return run


def _in_thread(cfg: AppConfig, profile: FirmwareProfile, opts: LoopOptions,
               ticks: _Ticks) -> _Run:
    cfg = replace(cfg, bus=replace(cfg.bus, channel=f"loopbench-{uuid.uuid4().hex}"))
    host_bus, plant_bus = open_bus(cfg.bus), open_bus(cfg.bus)
    try:
        plant = make_plant(cfg, plant_bus, profile)
        with RealtimePlantThread(plant):  # started first: the plant thread stays non-RT
            run = _run_appliance(cfg, profile, host_bus, plant.ft300, opts, ticks)
        c = plant.firmware.counters
        run.frames = c.rx_valid + c.tx
    finally:
        host_bus.shutdown()
        plant_bus.shutdown()
    return run


def _in_process(cfg: AppConfig, profile: FirmwareProfile, opts: LoopOptions,
                ticks: _Ticks) -> _Run:
    split = split_cpus() if opts.pin else None
    plant_sched = "default scheduler"
    with PlantProcess(cfg, profile) as plant:  # started first: the child stays non-RT
        pid = plant.pid
        assert pid is not None
        if split is not None:
            os.sched_setaffinity(pid, split[1])
        if opts.plant_realtime and realtime_priority(PLANT_PRIORITY, pid):
            plant_sched = f"SCHED_FIFO {PLANT_PRIORITY}"
        with on_cpus(split[0] if split else None):
            run = _run_appliance(cfg, profile, plant.bus, plant.force, opts, ticks,
                                 side_cpus=split[1] if split else None)
        run.frames = plant.bus.frames_sent + plant.bus.frames_received
    report = plant.report
    run.extra |= {
        "loop_cpus": sorted(split[0]) if split else None,
        "plant_cpus": sorted(split[1]) if split else None,
        "plant_scheduler": plant_sched,
        "plant_exit": ("no report" if report is None else report.error or "ok")
        + f" (code {plant.exitcode})",
        "plant_last_frame": str(report.last_received) if report and report.last_received
        else None,
        "ft300_samples": plant.force.received,
        "ft300_dropped": report.ft_samples_dropped if report else None,
    }
    return run


def run_loop_bench(cfg: AppConfig, profile: FirmwareProfile, *, seconds: float = 30.0,
                   realtime: bool = False, plant: PlantMode = "process", pin: bool = True,
                   plant_realtime: bool = False, stop: threading.Event | None = None
                   ) -> dict[str, Any]:
    """Run the appliance for ``seconds`` in real time (see :class:`LoopOptions`); every
    figure as a dict."""
    if plant not in PLANT_MODES:
        raise ValueError(f"plant must be one of {PLANT_MODES}, got {plant!r}")
    opts = LoopOptions(seconds, realtime, plant, pin, plant_realtime, stop)
    ticks = _Ticks(int(seconds * cfg.control.rate_hz) + 10)
    bare_before = bare_loop_ns()
    run = (_in_process if plant == "process" else _in_thread)(cfg, profile, opts, ticks)
    return _summary(cfg, profile, run, ticks, plant, min(bare_before, bare_loop_ns()))


def _sections(ticks: _Ticks, bare_ns: float) -> dict[str, Any]:
    """p50 and p99 of each tick section (us), and in bare-loop iterations."""
    k = ticks.count
    out: dict[str, Any] = {}
    for i, name in enumerate(TICK_SECTIONS):
        col = ticks.sections[:max(1, k - 1), i] * 1e6
        p50, p99 = float(np.median(col)), float(np.percentile(col, 99))
        out[name] = {"p50_us": round(p50, 1), "p99_us": round(p99, 1),
                     "p99_iterations": round(p99 * 1e3 / bare_ns)}
    return out


def _summary(cfg: AppConfig, profile: FirmwareProfile, run: _Run, ticks: _Ticks,
             plant: PlantMode, bare_ns: float) -> dict[str, Any]:
    k, wall, stats = ticks.count, run.wall_s, run.app.last_loop_stats
    rate = run.app.cfg.control.rate_hz  # the rate the boot chose
    period = np.diff(ticks.starts[:k]) * 1e3
    jitter = np.abs(period - 1e3 / rate) if k > 1 else np.zeros(1)
    compute = ticks.compute[:k] * 1e3 if k else np.zeros(1)
    critical = ticks.critical[:k] * 1e3 if k else np.zeros(1)
    p99_us = float(np.percentile(compute, 99)) * 1e3
    crit_p99_us = float(np.percentile(critical, 99)) * 1e3
    choice = run.app.rate_choice
    bits = EXTENDED_FRAME_BITS if profile.ids.extended else STANDARD_FRAME_BITS
    events = run.app.machine.events
    return {
        "plant": plant,
        "rate_hz_configured": [cfg.control.rate_hz, *cfg.control.fallback_rates_hz],
        "rate_hz_target": rate,
        "rate_choice": choice.reason if choice else None,
        "bare_loop_ns_per_iteration": round(bare_ns, 1),
        "compute_p99_iterations": round(p99_us * 1e3 / bare_ns),
        "critical_ms_median": round(float(np.median(critical)), 4),
        "critical_ms_p99": round(crit_p99_us / 1e3, 4),
        "critical_p99_iterations": round(crit_p99_us * 1e3 / bare_ns),
        "compute_budget_iterations": COMPUTE_BUDGET_ITERATIONS,
        "compute_within_budget": p99_us * 1e3 / bare_ns <= COMPUTE_BUDGET_ITERATIONS,
        "sections": _sections(ticks, bare_ns),
        "seconds": round(wall, 3),
        "ticks": int(k),
        "achieved_rate_hz": round(k / wall, 2),
        "missed_deadlines": int(stats.missed) if stats else None,
        "missed_pct": round(100.0 * stats.missed / max(1, stats.ticks + stats.missed), 4)
        if stats else None,
        "period_ms_median": round(float(np.median(period)), 4) if k > 1 else None,
        "jitter_ms_median": round(float(np.median(jitter)), 4),
        "jitter_ms_p99": round(float(np.percentile(jitter, 99)), 4),
        "jitter_ms_max": round(float(jitter.max()), 4),
        "compute_ms_median": round(float(np.median(compute)), 4),
        "compute_ms_p99": round(float(np.percentile(compute, 99)), 4),
        "can_frames_per_s": round(run.frames / wall, 1),
        "bus_load_pct_at_1mbit": round(100.0 * run.frames / wall * bits / 1e6, 2),
        "scheduler": run.scheduler,
        "reached_contact": any(e.to_state is State.IN_CONTACT for e in events),
        "faults": [e.cause for e in events if e.to_state is State.FAULT],
        "exit": run.reason,
        "phase_at_end": run.app.phase,
        "last_command": str(run.app.motor.last_command),
        **run.extra,
    }
