"""Choosing the control rate from this host's speed, at boot.

The appliance is built for a Raspberry Pi 4, whose core runs CPython about three times
slower than a desktop's, and a machine's speed can drift by several times from hour to
hour under load. So before it arms, the boot times the control path (the estimator,
the sensorless twin, the interlocks, the controller, the current limit, the codec and the
work deferred after the command, built fresh from the same configuration, on synthetic
in-contact data, one tick per period in real time, as the loop runs it) on this host,
and picks the highest configured rate (``control.rate_hz``, then
``control.fallback_rates_hz``) whose compute p99 fits in half the period, so that the
scheduler, the bus and the other threads keep the other half. If none fits, the
appliance refuses to arm and says why. In lockstep (simulated time) there is no
deadline to meet: the highest rate, without timing.

The speed reference beside every figure is the time of a bare ``s += i*i`` loop per
iteration (:func:`bare_loop_ns`): about 100 ns on a typical x86 core, 300 ns on a Pi 4.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from .. import protocol
from ..clock import MonotonicClock
from ..config.app import AppConfig
from ..control.dither import MIN_SAMPLES_PER_PERIOD
from ..estimation.model import NominalModel
from ..estimation.twin import SensorlessTwin, twin_every
from ..hardware.bus import send_frame
from ..hardware.driver import AkMotor
from ..plant.ipcbus import IpcBus, socket_pair
from ..protocol import MotorStatus
from ..protocol.profiles import FirmwareProfile
from ..safety.record import TickRecord
from ..safety.states import State
from .loop import SPIN_SHARE, DeadlineScheduler
from .wiring import build_controller, build_estimator, build_interlocks

BUDGET_SHARE = 0.5  # the control path's p99 may take this share of the period
WARMUP_TICKS = 50
TIMED_TICKS = 300
BATCHES = 5  # the p99 is the median of the batches' p99s: one preemption by another
#   process during the measurement (a property of the moment, not of the path) does not
#   decide the rate; the deadline interlock watches the real ticks
BARE_LOOP_ITERATIONS = 200_000
FRAMES = 250  # the synthetic statuses, encoded beforehand (the plant's work, not the path's)


@dataclass(frozen=True, slots=True)
class PathTiming:
    """The control path's compute time per tick on this host."""

    p50_s: float
    p99_s: float
    ticks: int
    bare_loop_ns: float  # the speed reference, measured in the same run

    @property
    def p99_iterations(self) -> float:
        """The p99 in bare-loop iterations: comparable across hosts and hours."""
        return self.p99_s * 1e9 / self.bare_loop_ns


#: how the boot times the control path at a period (injectable: a test plays a slow host)
PathTimer = Callable[[AppConfig, FirmwareProfile, NominalModel, float], PathTiming]


@dataclass(frozen=True, slots=True)
class RateChoice:
    rate_hz: float | None  # None: no configured rate fits
    reason: str
    timing: PathTiming | None = None


def bare_loop_ns(iterations: int = BARE_LOOP_ITERATIONS, *,
                 timer: Callable[[], float] = time.perf_counter) -> float:
    """Nanoseconds per iteration of a bare ``s += i*i`` loop (best of three), on ``timer``
    (wall time; ``time.process_time`` for CPU time, on a shared machine)."""
    best = math.inf
    for _ in range(3):
        s = 0
        t0 = timer()
        for i in range(iterations):
            s += i * i
        best = min(best, timer() - t0)
    return best * 1e9 / iterations


def rates(cfg: AppConfig) -> list[tuple[float, str | None]]:
    """Every configured rate, highest first, each with why it cannot be used (None: it
    can): a fallback must be below ``rate_hz`` and sample the sensorless dither."""
    c = cfg.control
    out: list[tuple[float, str | None]] = [(c.rate_hz, None)]
    for r in c.fallback_rates_hz:
        if r >= c.rate_hz:
            continue
        why = None
        if (c.feedback == "sensorless" and c.sensorless_dither_a > 0
                and r < MIN_SAMPLES_PER_PERIOD * c.sensorless_dither_hz):
            why = (f"the {c.sensorless_dither_hz:g} Hz dither needs "
                   f"{MIN_SAMPLES_PER_PERIOD * c.sensorless_dither_hz:g} Hz")
        out.append((r, why))
    return out


def choose_rate(cfg: AppConfig, measure: Callable[[float], PathTiming] | None
                ) -> RateChoice:
    """The highest usable rate whose half period holds the control path's p99 as
    ``measure(period_s)`` times it at that rate (None: lockstep, the highest rate)."""
    usable = rates(cfg)
    if measure is None:
        top = usable[0][0]
        return RateChoice(top, f"{top:g} Hz: simulated time (lockstep), no deadline to meet")
    skipped: list[str] = []
    timing: PathTiming | None = None
    for r, why in usable:
        if why is not None:
            skipped.append(f"{r:g} Hz ({why})")
            continue
        timing = measure(1.0 / r)
        p99_us = timing.p99_s * 1e6
        budget_us = BUDGET_SHARE * 1e6 / r
        ref = f"bare loop {timing.bare_loop_ns:.0f} ns/iteration"
        if p99_us <= budget_us:
            note = f"; not {', '.join(skipped)}" if skipped else ""
            return RateChoice(r, f"{r:g} Hz: control path p99 {p99_us:.0f} us fits half the "
                              f"period ({budget_us:.0f} us; {ref}){note}", timing)
        skipped.append(f"{r:g} Hz (p99 {p99_us:.0f} us > {budget_us:.0f} us)")
    return RateChoice(None, f"no configured rate fits this host: tried "
                      f"{', '.join(skipped)}", timing)


def time_control_path(cfg: AppConfig, profile: FirmwareProfile, model: NominalModel,
                      period_s: float, *, ticks: int = TIMED_TICKS,
                      warmup: int = WARMUP_TICKS) -> PathTiming:
    """Time the control path ``ticks`` times on synthetic in-contact data (after
    ``warmup``), one tick every ``period_s`` of real time, as the loop runs it (asleep,
    then awake for the end of the period, loop.py): a tick that wakes from sleep costs
    two to three times one run back to back (caches and the CPU have gone cold), so
    back-to-back timing would choose too high a rate. The
    garbage collector is off, as in the loop."""
    rig = _Rig(cfg, profile, model, period_s)
    was_enabled = gc.isenabled()
    gc.disable()
    times = []
    pc = time.perf_counter
    sched = DeadlineScheduler(MonotonicClock(), 1.0 / period_s, spin_share=SPIN_SHARE)
    try:
        for k in range(warmup + ticks):
            rig.before(k)
            sched.wait()  # asleep, then awake to the deadline, as the loop waits
            t0 = pc()
            rig.tick(k)
            if k >= warmup:
                times.append(pc() - t0)
    finally:
        rig.close()
        if was_enabled:
            gc.enable()
    size = max(1, len(times) // BATCHES)
    batches = [sorted(times[i:i + size]) for i in range(0, size * BATCHES, size)]
    p99s = sorted(_percentile(b, 0.99) for b in batches if b)
    return PathTiming(p50_s=_percentile(sorted(times), 0.5), p99_s=p99s[len(p99s) // 2],
                      ticks=ticks, bare_loop_ns=bare_loop_ns())


def _percentile(ordered: list[float], q: float) -> float:
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))]


class _Rig:
    """The control path's pieces, fresh from the configuration, fed a probe that holds
    5 N on tissue moving 5 mm: the per-tick work of IN_CONTACT. The driver is real, on an
    inter-process bus (a socket pair) whose other end answers each tick with a status
    before the tick starts, as a motor's reply is waiting when the loop wakes."""

    def __init__(self, cfg: AppConfig, profile: FirmwareProfile, model: NominalModel,
                 period_s: float) -> None:
        c = cfg.control
        self.profile, self.cfg, self.dt = profile, cfg, period_s
        self.est = build_estimator(cfg, model, profile)
        self.est.prepare(self.dt)
        self.est.split_phase(self.dt)
        self.twin = (SensorlessTwin(model, self.est.belt, self.est.tuning)
                     if c.feedback == "fused" else None)
        self.every = twin_every(1.0 / period_s)
        self.locks = build_interlocks(cfg, model, profile)
        self.ctl = build_controller(replace(cfg, control=replace(c, force_n=5.0)), model)
        self.r = cfg.geometry.pulley_radius_m
        self.amps = 5.0 / model.force_per_amp
        self.mid = cfg.motor.motor_id
        self.est.update_encoder(0.03, 0.0, self.dt)
        self.started = False
        self.frames = [protocol.encode_reply(profile, MotorStatus(
            self.mid, self._x(k) / self.r, self._v(k) / self.r, self.amps, 30.0, 0))
            for k in range(FRAMES)]
        host, peer = socket_pair()
        self.host, self.peer = IpcBus(host, channel="rate-rig"), IpcBus(peer, channel="rig")
        self.motor = AkMotor(self.host, profile, self.mid, clock=time.monotonic)

    def before(self, k: int) -> None:
        """Untimed: the motor's side (the last command taken, this tick's status sent)."""
        while self.peer.recv(0.0) is not None:
            pass
        send_frame(self.peer, self.frames[k % FRAMES])

    def close(self) -> None:
        self.host.shutdown()
        self.peer.shutdown()

    def _x(self, k: int) -> float:
        return 0.03 + 0.0025 * math.sin(2 * math.pi * k / FRAMES)

    def _v(self, k: int) -> float:
        return 0.0025 * 2 * math.pi / (FRAMES * self.dt) * math.cos(2 * math.pi * k / FRAMES)

    def tick(self, k: int) -> None:
        t = k * self.dt
        x, v = self._x(k), self._v(k)
        st = self.motor.poll()
        est = self.est
        est.advance(self.amps, self.dt)
        if st is not None:  # it is waiting (sent before the tick), unless the OS lost it
            est.update_encoder(st.position_rad * self.r, st.velocity_rad_s * self.r, self.dt)
        if k % 10 == 0:
            est.update_force(5.0 + 0.05 * math.sin(k), t - 0.01)
        e = est.estimate(self.amps, self.dt)
        rec = TickRecord(t, State.IN_CONTACT, st, 0.0, True, 0, e, est.healthy(), 0.0, 5.0,
                         5.0, 0.005, 5.0, x, 5.0, math.nan, v, v, math.nan, 0)
        limits = self.locks.assess(rec)
        if not self.started:
            self.ctl.start(self.amps, 5.0, e)
            self.started = True
        amps = self.ctl.step(5.0, e, self.dt)
        amps = self.locks.limit_current(amps, limits, rec, max_a=6.0, peak_a=10.0)
        self.motor.command_current(max(-6.0, min(6.0, amps)))
        # the deferred half: the appliance does it after the command is sent
        est.finish(self.amps, self.amps)
        if self.twin is not None and k % 10:
            if self.twin.pending:
                self.twin.correct(self.dt)
            elif k % self.every == 0:
                self.twin.predict(self.amps, self.every * self.dt, x, v, self.amps)


__all__ = ["PathTimer", "PathTiming", "RateChoice", "bare_loop_ns", "choose_rate", "rates",
           "time_control_path"]
