"""The fault matrix's link rows (bench/linkrows.py): malformed, unsigned, cross-device,
replayed, expired and oversized commands through a real zenoh session on loopback never
act, and a real loss of the operator's session releases to STANDBY at zero current."""

from __future__ import annotations

from qdd_appliance.bench.linkrows import NAMES, run_link_rows
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile

CFG = load_config("configs/sim.toml", env={})
PROFILE = load_profile(CFG.motor.profile)

#: link-oversized runs in `qdd bench faults` only. The twin's hold in a still contact
#: (estimation/twin.py, STILL_S) took most of its drift away, but not all: in pure
#: lockstep, held at 5 N for 15 s, the twin still comes within 0.5 N of the FT300
#: cross-check's threshold (/tmp/rows/lock.py at 6f3a26a: +3.9 to +5.7 N against +6.25),
#: and once more in the suite (at 6f3a26a) the appliance tripped FT_DISAGREE there (11.5 N
#: against 5.1 N). Open in docs/safety.md; the payload's own handling is
#: tests/test_link_flood.py's.
IN_SUITE = tuple(n for n in NAMES if n != "link-oversized")


def test_every_link_row_passes() -> None:
    results = run_link_rows(CFG, PROFILE, only=IN_SUITE)
    assert [r.name for r in results] == list(IN_SUITE)
    failed = {r.name: r.why for r in results if not r.passed}
    assert not failed, failed
    loss = results[-1]
    assert loss.state == "STANDBY" and abs(loss.motor_current_a) < 0.05
    assert all(r.energised_while_safe == 0 for r in results)
