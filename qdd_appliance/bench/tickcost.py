"""The control tick's cost per section, in lockstep (issue 11's compute budget).

``python -m qdd_appliance.bench.tickcost [--scenario breathing]`` runs one fixed lockstep
trial (``qdd bench force``'s default controller, fused, 1 kHz: contact, then 8 s of the
surface's motion) and prints, for the ticks from 3 s on, each section's median and p90 in
microseconds (wall time: a section is too short to be preempted often) and in iterations
of a bare ``s += i*i`` loop timed in CPU time in the same run, and the run's CPU time
(time.process_time) split into the plant's share (its advance_to) and the rest (the
appliance and the bus), as a multiple of real time scaled to 100 ns per bare-loop
iteration (the issue's 20x).

Medians and CPU time hold up on a shared machine where a wall-clock p99 does not; for a
count that does not depend on the load at all, run it under
``valgrind --tool=callgrind`` (``--scenario sudden`` is the shorter trial).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..appliance.core import TICK_SECTIONS, Appliance
from ..appliance.ratechoice import bare_loop_ns
from ..config.app import load_config
from ..plant.sim import VirtualPlant
from ..protocol.profiles import load_profile
from . import trial as tr

SETTLE_S = 3.0  # the ticks counted start here (in contact, out of the approach)
REFERENCE_NS = 100.0  # the "typical core": 100 ns per bare-loop iteration


def bare_loop_cpu_ns() -> float:
    """CPU time (not wall time: the machine may be shared) per bare-loop iteration (ns)."""
    return bare_loop_ns(1_000_000, timer=time.process_time)


def _timed_cycle(rows: list[list[float]], at_settle: list[float],
                 orig: Callable[[Appliance, float, float], float]) -> Callable[..., float]:
    def cycle(self: Appliance, now: float, dt: float) -> float:
        amps = orig(self, now, dt)
        m = self.marks
        if now >= SETTLE_S:
            if not at_settle:  # the CPU time when the counted ticks begin
                at_settle.append(time.process_time())
            rows.append([m[1] - m[0], m[2] - m[1], m[3] - m[2], m[4] - m[3], m[5] - m[4],
                         m[4] - m[0], m[5] - m[0]])
        return amps
    return cycle


def measure(scenario: str, config: str) -> dict[str, Any]:
    """One trial (trial.py: contact, then ``TRIAL_S`` of the surface's motion)."""
    cfg = load_config(config)
    profile = load_profile(cfg.motor.profile)
    case = tr.Case(scenario, 5.0, cfg.control.controller, "fused", cfg.control.rate_hz, 1,
                   cfg.sim.params, role="default")
    rows: list[list[float]] = []
    plant_s: list[float] = [0.0]
    at_settle: list[float] = []
    orig_cycle, orig_advance = Appliance.cycle, VirtualPlant.advance_to

    def advance_to(plant: VirtualPlant, t: float, inbound: Any = None) -> None:
        t0 = time.process_time()
        orig_advance(plant, t, inbound)
        plant_s[0] += time.process_time() - t0

    bare, bare_wall = bare_loop_cpu_ns(), bare_loop_ns()
    Appliance.cycle = _timed_cycle(rows, at_settle, orig_cycle)  # type: ignore[method-assign]
    VirtualPlant.advance_to = advance_to  # type: ignore[method-assign,assignment]
    try:
        cpu0 = time.process_time()
        result = tr.run_trial(cfg, profile, case)
        cpu_end = time.process_time()
    finally:
        Appliance.cycle = orig_cycle  # type: ignore[method-assign]
        VirtualPlant.advance_to = orig_advance  # type: ignore[method-assign]
    bare = min(bare, bare_loop_cpu_ns())  # the machine's speed: the better of before and after
    sim_s = tr.MOTION_START_S + tr.window_s(case)
    cpu, steady_cpu = cpu_end - cpu0, cpu_end - at_settle[0]  # (with the stop's fade-out)
    a = np.array(rows) * 1e6
    names = [*TICK_SECTIONS[:5], "critical", "compute"]
    sections = {n: {"p50_us": float(np.median(a[:, j])),
                    "p90_us": float(np.percentile(a[:, j], 90))} for j, n in enumerate(names)}
    return {"bare_loop_ns": bare, "bare_loop_wall_ns": bare_wall, "ticks": len(rows),
            "sim_s": sim_s, "cpu_s": cpu, "steady_cpu_s": steady_cpu,
            "steady_x_scaled": (sim_s - SETTLE_S) / steady_cpu * bare / REFERENCE_NS,
            "plant_cpu_s": plant_s[0], "realtime_x_scaled": sim_s / cpu * bare / REFERENCE_NS,
            "rmse_n": result.true.rmse_n, "sections": sections}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="breathing")
    ap.add_argument("--config", default="configs/sim.toml")
    args = ap.parse_args(argv)
    r = measure(args.scenario, args.config)
    bare = r["bare_loop_ns"]
    print(f"bare loop {bare:.1f} ns/iteration in CPU time ({r['bare_loop_wall_ns']:.1f} in wall "
          f"time, ratechoice.bare_loop_ns); "
          f"{r['ticks']} ticks from {SETTLE_S:.0f} s; rmse {r['rmse_n']:.6f} N")
    for name, s in r["sections"].items():
        p50, p90 = s["p50_us"], s["p90_us"]
        print(f"  {name:10s} p50 {p50:6.1f} us ({p50 * 1e3 / bare:5.0f} it)"
              f"   p90 {p90:6.1f} us ({p90 * 1e3 / bare:5.0f} it)")
    cpu, plant = r["cpu_s"], r["plant_cpu_s"]
    print(f"lockstep: {r['sim_s']:.1f} sim s in {cpu:.2f} CPU s (plant {plant:.2f} s, "
          f"{100 * plant / cpu:.0f} %): {r['sim_s'] / cpu:.2f}x real time, "
          f"{r['realtime_x_scaled']:.2f}x scaled to {REFERENCE_NS:.0f} ns/iteration; from "
          f"{SETTLE_S:.0f} s on (no boot): {r['steady_x_scaled']:.2f}x scaled")


if __name__ == "__main__":
    main()
