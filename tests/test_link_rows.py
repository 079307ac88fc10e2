"""The fault matrix's link rows (bench/linkrows.py): malformed, unsigned, cross-device,
replayed, expired and oversized commands through a real zenoh session on loopback never
act, and a real loss of the operator's session releases to STANDBY at zero current."""

from __future__ import annotations

from qdd_appliance.bench.linkrows import NAMES, run_link_rows
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile

CFG = load_config("configs/sim.toml", env={})
PROFILE = load_profile(CFG.motor.profile)

#: every row, link-oversized again: its FT_DISAGREE trips on a healthy FT300 were the
#: sensorless twin's speed chattering around a stuck gearbox in the long still hold, its
#: contact force taking the static friction (docs/safety.md; estimation/twin.py); the
#: payload's own handling is tests/test_link_flood.py's
IN_SUITE = NAMES


def test_every_link_row_passes() -> None:
    results = run_link_rows(CFG, PROFILE, only=IN_SUITE)
    assert [r.name for r in results] == list(IN_SUITE)
    failed = {r.name: r.why for r in results if not r.passed}
    assert not failed, failed
    loss = results[-1]
    assert loss.state == "STANDBY" and abs(loss.motor_current_a) < 0.05
    assert all(r.energised_while_safe == 0 for r in results)
