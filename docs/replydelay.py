"""The reply-delay fault row at other delays and seeds (docs/safety.md, reply-delay-5ms).

Usage (from the repository root, lockstep, deterministic per seed):

    PYTHONPATH=. python docs/replydelay.py DELAY_S [SEEDS]

Runs ``qdd bench faults``' loop row with the plant's status replies DELAY_S late, for
seeds 1..SEEDS (5), 3 s after the injection, and prints how each ended, what latched and
the true contact force's peak. Not part of the package: a script docs/safety.md cites.
"""

from __future__ import annotations

import sys

from qdd_appliance.bench.faultrows import Row, _hook
from qdd_appliance.bench.faults import fault_config, run_row
from qdd_appliance.cli.common import load
from qdd_appliance.safety.machine import State


def main(argv: list[str]) -> None:
    delay_s = float(argv[0])
    seeds = int(argv[1]) if len(argv) > 1 else 5
    cfg, profile = load("configs/sim.toml", ())
    cfg = fault_config(cfg)
    for seed in range(1, seeds + 1):
        row = Row(f"reply-delay-{delay_s * 1000:g}ms", _hook(reply_delay_s=delay_s),
                  State.IN_CONTACT, after_s=3.0)
        r = run_row(cfg, profile, row, seed=seed)
        print(f"delay {delay_s * 1000:g} ms, seed {seed}: {r.state} {r.faults}, "
              f"peak {r.peak_force_n:.2f} N", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
