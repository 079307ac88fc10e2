"""``qdd rig run``: the paper's tissue-motion profiles played through the platform driver.

A profile is the platform's position (mm from home) against time: the paper's breathing
(9.9 mm amplitude at 14.6 cycles/min), its sudden movement (20 mm in 0.25 s up and
0.25 s down) or a CSV of ``t_s,position_mm``, repeated ``cycles`` times. It is checked
against the soft limits before anything moves (every sample of it, at the loop's
period), then played: each period a position command, then the driver's status check;
the tracking error is the platform's reported position less the profile at the time
the status is read. On a sim config a virtual AK80-9 (app.platformsim) answers on the
platform's id, in lockstep or in real time; on the device the configured bus is used.
It listens first and refuses if another sender commands the platform's motor. Every
exit leaves the platform at zero current (the driver's ``with`` block).
"""

from __future__ import annotations

import math
import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..clock import Clock, LockstepClock, MonotonicClock
from ..config.app import AppConfig
from ..errors import ConfigError
from ..hardware.bus import BusConfig, open_bus
from ..hardware.driver import refuse_other_commander
from ..hardware.platform import PlatformSettings, TissuePlatform, ids_clash
from ..plant.disturbance import Breathing, CsvMotion, Sudden
from ..plant.sim import RealtimePlantThread
from ..protocol import CanFrame
from ..protocol.profiles import load_profile
from .platformsim import virtual_platform

PERIOD_S = 0.002  # the platform's command period (500 Hz; its position loop is its own)
BREATHING = Breathing(amplitude_m=0.0099, cycles_per_min=14.6)
SUDDEN_REST_S = 0.5  # at home before and after each sudden movement
SUDDEN = Sudden(height_m=0.020, rise_s=0.25, fall_s=0.25, start_s=SUDDEN_REST_S)
LISTEN_S = 0.1  # listened to first, sending nothing
START_TOLERANCE_MM = 0.5  # a profile starts at home: the platform is homed where it stands


@dataclass(frozen=True)
class PositionProfile:
    name: str
    cycle_s: float
    cycles: int
    _one: Callable[[float], float]  # mm over one cycle

    @property
    def duration_s(self) -> float:
        return self.cycle_s * self.cycles

    def cycle_end(self) -> float:
        """Where one cycle ends (mm): where the next must start."""
        return self._one(self.cycle_s)

    def __call__(self, t: float) -> float:
        if t >= self.duration_s:
            return self.cycle_end()
        return self._one(t % self.cycle_s)


def make_profile(spec: str, cycles: int) -> PositionProfile:
    """``breathing``, ``sudden`` or the path of a ``t_s,position_mm`` CSV."""
    if cycles < 1:
        raise ConfigError(f"--cycles must be at least 1, got {cycles}", key="--cycles")
    if spec == "breathing":
        return PositionProfile("breathing", 60.0 / BREATHING.cycles_per_min, cycles,
                               lambda t: BREATHING(t) * 1000.0)
    if spec == "sudden":
        cycle = SUDDEN_REST_S * 2 + SUDDEN.rise_s + SUDDEN.fall_s
        return PositionProfile("sudden", cycle, cycles, lambda t: SUDDEN(t) * 1000.0)
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(f"--profile {spec!r} is neither breathing, sudden nor a CSV file",
                          key="--profile")
    csv = CsvMotion(path)  # t_s, displacement_mm: the plant's motion CSV format
    # CsvMotion keeps its times to itself: its last is the cycle (a public duration on it
    # is the plant owner's to add)
    return PositionProfile(path.name, csv.duration_s, cycles, lambda t: csv(t) * 1000.0)


def refusals(profile: PositionProfile, settings: PlatformSettings,
             period_s: float = PERIOD_S) -> list[str]:
    """Every reason the profile may not be played (empty: it may)."""
    s, out = settings, []
    n = math.ceil(profile.cycle_s / period_s)
    samples = [(k * period_s, profile(k * period_s)) for k in range(n + 1)]
    bad = [(t, x) for t, x in samples if not math.isfinite(x)]
    if bad:
        return [f"position is not finite at t={bad[0][0]:.3f} s"]
    t_hi, hi = max(samples, key=lambda p: p[1])
    t_lo, lo = min(samples, key=lambda p: p[1])
    if hi > s.max_mm:
        out.append(f"reaches {hi:.2f} mm at t={t_hi:.3f} s, above platform.max_mm "
                   f"{s.max_mm:g} mm")
    if lo < s.min_mm:
        out.append(f"reaches {lo:.2f} mm at t={t_lo:.3f} s, below platform.min_mm "
                   f"{s.min_mm:g} mm")
    start = samples[0][1]
    if abs(start) > START_TOLERANCE_MM:
        out.append(f"starts at {start:.2f} mm, not at home (0 mm, within "
                   f"{START_TOLERANCE_MM:g} mm)")
    end = profile.cycle_end()
    if profile.cycles > 1 and abs(end - start) > START_TOLERANCE_MM:
        out.append(f"a cycle ends at {end:.2f} mm, not where it starts ({start:.2f} mm): "
                   "it cannot repeat")
    return out


@dataclass(frozen=True)
class RigResult:
    profile: str
    cycles: int
    duration_s: float
    samples: int
    rms_mm: float
    max_mm: float
    peak_mm: float  # the profile's largest excursion from home
    stopped: bool  # ended early by Ctrl-C
    last_command: CanFrame | None

    def line(self) -> str:
        end = " (stopped early)" if self.stopped else ""
        return (f"{self.profile}: {self.cycles} cycle(s), {self.duration_s:.2f} s, "
                f"{self.samples} samples, peak {self.peak_mm:.2f} mm: tracking error "
                f"RMS {self.rms_mm:.3f} mm, max {self.max_mm:.3f} mm{end}")


def play(platform: TissuePlatform, profile: PositionProfile, clock: Clock, *,
         period_s: float = PERIOD_S, stop: threading.Event | None = None,
         each: Callable[[float], bool] | None = None) -> tuple[list[float], bool]:
    """Play ``profile`` from home; the tracking errors (mm), and whether stopped early.
    ``each`` is called every period with the time since the start, after the status:
    False ends the profile there (early)."""
    errors: list[float] = []
    t0, k = clock.now(), 0
    n = round(profile.duration_s / period_s)
    while k < n:
        if stop is not None and stop.is_set():
            return errors, True
        platform.move_to(profile(k * period_s))
        k += 1
        clock.sleep_until(t0 + k * period_s)
        status = platform.update()
        errors.append(platform.position_mm(status) - profile(clock.now() - t0))
        if each is not None and not each(clock.now() - t0):
            return errors, True
    return errors, False


@contextmanager
def platform_on(cfg: AppConfig, *, lockstep: bool) -> Iterator[tuple[TissuePlatform, Clock]]:
    """The configured platform's driver, on the device's bus or beside a virtual AK80-9."""
    pc = cfg.platform
    prof = load_profile(pc.profile)
    if not cfg.sim.enabled:
        if not pc.enabled:
            raise ConfigError("must be true to drive the platform on the device",
                              source=cfg.source, key="platform.enabled")
        bus = open_bus(cfg.bus)
        try:
            with TissuePlatform(bus, prof, pc.motor_id, pc.settings, MonotonicClock()) as p:
                yield p, p.clock
        finally:
            bus.shutdown()
        return
    bus_cfg = BusConfig("virtual", f"rig-{uuid.uuid4().hex}")
    plant_bus, host_bus = open_bus(bus_cfg), open_bus(bus_cfg)
    try:
        plant = virtual_platform(plant_bus, prof, pc.motor_id, pc.settings.lead_mm_per_rev,
                                 seed=cfg.sim.seed)
        if lockstep:
            clock = LockstepClock()
            clock.add_hook(plant.advance_to)
            with TissuePlatform(host_bus, prof, pc.motor_id, pc.settings, clock) as p:
                yield p, clock
        else:
            with RealtimePlantThread(plant), TissuePlatform(
                    host_bus, prof, pc.motor_id, pc.settings, MonotonicClock()) as p:
                yield p, p.clock
    finally:
        plant_bus.shutdown()
        host_bus.shutdown()


def run_rig(cfg: AppConfig, spec: str, cycles: int, *, lockstep: bool,
            stop: threading.Event | None = None) -> RigResult:
    """Check, home, play, stop: raises ConfigError (refused before anything moved) or
    the driver's PlatformFault / BusError (the platform then at zero current)."""
    pc = cfg.platform
    prof = load_profile(pc.profile)
    if ids_clash(prof, pc.motor_id, load_profile(cfg.motor.profile), cfg.motor.motor_id):
        raise ConfigError(f"{pc.motor_id} clashes on the bus with motor.id "
                          f"{cfg.motor.motor_id} ({cfg.motor.profile})", source=cfg.source,
                          key="platform.id")
    profile = make_profile(spec, cycles)
    reasons = refusals(profile, pc.settings)
    if reasons:
        raise ConfigError(f"profile {profile.name} refused (nothing moved): "
                          + "; ".join(reasons), key="--profile")
    with platform_on(cfg, lockstep=lockstep) as (platform, clock):
        # another `qdd rig run` (or anything) commanding the platform: two would fight
        refuse_other_commander(platform.motor, clock, listen_s=LISTEN_S, period_s=0.01)
        platform.home_configured()
        errors, stopped = play(platform, profile, clock, stop=stop)
        platform.close()
        last = platform.motor.last_command
    n = len(errors)
    rms = math.sqrt(sum(e * e for e in errors) / n) if n else math.nan
    peak = max(abs(profile(k * PERIOD_S)) for k in range(int(profile.cycle_s / PERIOD_S) + 1))
    return RigResult(profile.name, cycles, n * PERIOD_S, n, rms,
                     max((abs(e) for e in errors), default=math.nan), peak, stopped, last)


__all__ = ["PERIOD_S", "PositionProfile", "RigResult", "make_profile", "platform_on", "play",
           "refusals", "run_rig"]
