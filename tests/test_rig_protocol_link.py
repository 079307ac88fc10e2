"""``qdd rig protocol --remote`` against a real-time appliance on the virtual plant: the
link rig's appliance (paced to the wall, its link service on loopback, signed commands),
commanded through :class:`LinkedAppliance` (an Operator and a Monitor over zenoh), the
virtual AK80-9 platform beside it in real time. One trial with the platform held still
for 0.3 s: what is under test is the link's half (ready, arm, contact, telemetry,
release, disarm), not the profile (test_rig_protocol_remote.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from qdd_appliance.app.platformrun import PositionProfile
from qdd_appliance.app.recording import read_state
from qdd_appliance.bench.linkedrig import link_rig
from qdd_appliance.bench.protocol import ProtocolSpec
from qdd_appliance.bench.protocolremote import RemoteTiming, linked, run_remote_protocol
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.states import State

from .clirun import ROOT

_CFG = load_config(str(ROOT / "configs/sim.toml"))
# a busy test machine stalls this process for a second or two now and then: the virtual
# platform's thread with it, which its driver would take for a dead motor (0.1 s)
CFG = replace(_CFG, platform=replace(_CFG.platform, settings=replace(
    _CFG.platform.settings, status_timeout_s=5.0)))
STILL = PositionProfile("still", 0.3, 1, lambda _: 0.0)


def test_one_trial_against_a_running_appliance_over_the_link(tmp_path: Path) -> None:
    said: list[str] = []
    with link_rig(CFG, load_profile(CFG.motor.profile)) as rig:
        result = run_remote_protocol(
            CFG, ProtocolSpec(("breathing",), (5.0,), 1), tmp_path,
            lambda: linked(rig.operator, rig.device), timing=RemoteTiming(settle_s=0.1),
            profile_of=lambda _: STILL, say=said.append)
        assert rig.wait(lambda: rig.app.state is State.STANDBY)
        assert rig.hot[0] == 0 and not rig.errors  # never a current when not energised
    (trial,) = result.trials
    assert not trial.tripped and trial.exit_reason == "duration reached", trial
    assert 3.0 < trial.measured["mean_n"] < 7.0  # the FT300, in contact, as telemetry had it
    phases = read_state(tmp_path / "breathing-5N-trial1")["phase"]
    assert phases[0] in ("STANDBY", "ARMED") and "IN_CONTACT" in phases
    assert phases[-1] == "STANDBY" and said == []  # released; the disarm acknowledged
