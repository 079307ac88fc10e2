"""The sensorless twin against the FT300 in still holds (issue 15, link-oversized).

Usage (from the repository root, lockstep, deterministic per seed):

    PYTHONPATH=. python docs/twinholds.py holds SEED0 N DURATION_S COMMANDS
    PYTHONPATH=. python docs/twinholds.py dead SEEDS HOLDS_S [FORCE_N]

``holds``: N holds at 5 N in the link rows' rig (SEED0.. seed the arm time and the times of
COMMANDS set-force commands); per hold the smallest margin of the FT300 plausibility
check (its allowance minus the twin's excess over the FT300, both low-passed as the check
does, from its settling time after contact), when, the worst excess, trips, end state.
``MOTION=breathing`` in the environment moves the surface.
``dead``: the FT300 dies (gain 0) after a still hold of each of HOLDS_S (comma-separated)
for seeds 0..SEEDS-1; the trip's delay and the true contact force's peak.
Not part of the package: a script docs/safety.md cites. It reads the interlocks' state.
"""

from __future__ import annotations

import math
import os
import random
import sys
import threading
from dataclasses import replace
from typing import Any

import qdd_appliance.safety.checks as checks
import qdd_appliance.safety.machine as machine
from qdd_appliance.app.rig import configured_rig
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile

CFG = load_config("configs/sim.toml", env={})
PROFILE = load_profile(CFG.motor.profile)
TRIPS: list[tuple[float, str]] = []
_trip = machine.SafetyMachine.trip


def _logged_trip(self: Any, trip: Any, t: float) -> Any:
    TRIPS.append((round(t, 3), trip.fault.name))
    return _trip(self, trip, t)


def _cfg(force_n: float) -> Any:
    return replace(CFG, control=replace(CFG.control, auto_arm=False, force_n=force_n),
                   sim=replace(CFG.sim, enabled=True,
                               params=replace(CFG.sim.params, surface_m=0.010)))


def hold(seed: int, duration_s: float, commands: int) -> tuple[float, float, float, str]:
    rng = random.Random(seed)
    cfg = _cfg(5.0)
    rig = configured_rig(cfg, PROFILE, motion=os.environ.get("MOTION", "none"), seed=1,
                         prefix="th")
    app = rig.appliance(cfg)
    app.exit_on_fault = False
    t_arm = 0.3 + rng.random() * 0.5
    times = sorted(t_arm + 1.0 + rng.random() * (duration_s - 1.5) for _ in range(commands))
    st: dict[str, Any] = {"armed": False, "i": 0, "margin": math.inf, "when": 0.0,
                          "excess": -math.inf, "contact": None}
    il = app.interlocks

    def on_tick(t: float) -> None:
        if not st["armed"] and t >= t_arm:
            app.submit("arm")
            st["armed"] = True
        while st["i"] < len(times) and t >= times[st["i"]]:
            app.submit("set_force", 5.0)
            st["i"] += 1
        if app.state.name != "IN_CONTACT":
            st["contact"] = None
            return
        if st["contact"] is None:
            st["contact"] = t
        if t - st["contact"] >= checks.CONSISTENCY_SETTLE_S and math.isfinite(il._model_lp):
            excess = il._model_lp - il._ft_lp
            allowed = il.cfg.ft_disagree_n + checks.CONSISTENCY_FRACTION * max(0.0, il._ft_lp)
            if allowed - excess < st["margin"]:
                st["margin"], st["when"] = allowed - excess, t
            st["excess"] = max(st["excess"], excess)

    app.run(threading.Event(), duration_s=duration_s, on_tick=on_tick)
    rig.close()
    return st["margin"], st["when"], st["excess"], app.state.name


def dead(seed: int, hold_s: float, force_n: float) -> str:
    rng = random.Random(seed)
    cfg = _cfg(force_n)
    rig = configured_rig(cfg, PROFILE, motion="none", seed=1, prefix="td")
    app = rig.appliance(cfg)
    app.exit_on_fault = True
    t_arm = 0.3 + rng.random() * 0.5
    st: dict[str, Any] = {"armed": False, "contact": None, "dead": None, "peak": 0.0}

    def on_tick(t: float) -> None:
        if not st["armed"] and t >= t_arm:
            app.submit("arm")
            st["armed"] = True
        if st["contact"] is None and app.state.name == "IN_CONTACT":
            st["contact"] = t
        if st["contact"] is not None and st["dead"] is None and t >= st["contact"] + hold_s:
            st["dead"] = t
            rig.plant.faults.ft_gain = 0.0
        if st["dead"] is not None:
            st["peak"] = max(st["peak"], rig.plant.state.contact_n)

    why = app.run(threading.Event(), duration_s=hold_s + 4.0, on_tick=on_tick)
    rig.close()
    tripped = st["dead"] is not None and app.state.name == "FAULT"
    delay = f"{(app.machine.since - st['dead']) * 1000:.0f} ms" if tripped else "-"
    return (f"seed {seed} hold {hold_s:g} s -> {app.state.name} after {delay}, "
            f"peak {st['peak']:.2f} N: {why[:70]}")


def main(argv: list[str]) -> None:
    machine.SafetyMachine.trip = _logged_trip  # type: ignore[method-assign]
    if argv[0] == "holds":
        seed0, n, duration_s, commands = int(argv[1]), int(argv[2]), float(argv[3]), int(argv[4])
        margins = []
        for seed in range(seed0, seed0 + n):
            TRIPS.clear()
            margin, when, excess, state = hold(seed, duration_s, commands)
            margins.append(margin)
            print(f"{seed:3d} margin {margin:6.2f} N at {when:6.2f} s, excess {excess:5.2f} N, "
                  f"trips {TRIPS} {state}", flush=True)
        print(f"min margin {min(margins):.2f} N over {n} holds")
    elif argv[0] == "dead":
        force_n = float(argv[3]) if len(argv) > 3 else 5.0
        for seed in range(int(argv[1])):
            for hold_s in map(float, argv[2].split(",")):
                print(dead(seed, hold_s, force_n), flush=True)
    else:
        raise SystemExit(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
