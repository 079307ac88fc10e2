"""The self-test checks the motor's own command timeout instead of trusting the profile
(issue 15's red team: the self-test trusted the profile's firmware timeout)."""

from __future__ import annotations

from dataclasses import replace

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.faults import Fault
from qdd_appliance.safety.states import State

CFG = load_config("configs/sim.toml", env={})
CHECKED = replace(CFG, safety=replace(CFG.safety, verify_firmware_timeout=True))
PROFILE = load_profile(CFG.motor.profile)


def _boot(timeout_off: bool) -> tuple[State, Fault, str, float]:
    rig = configured_rig(CHECKED, PROFILE, motion="none", prefix="fwtimeout")
    try:
        rig.plant.faults.no_command_timeout = timeout_off
        app = rig.appliance(CHECKED)
        app.boot()
        return (app.state, app.machine.faults, app.machine.fault_cause,
                app.motor.last_command_current_a)
    finally:
        rig.close()


def test_a_motor_that_stops_alone_passes() -> None:
    state, faults, cause, last_a = _boot(timeout_off=False)
    assert state is State.STANDBY, cause
    assert faults == Fault.NONE and last_a == 0.0


def test_a_motor_that_holds_its_last_command_is_refused() -> None:
    state, faults, cause, last_a = _boot(timeout_off=True)
    assert state is State.FAULT and faults & Fault.SELFTEST
    assert "its own timeout is not the profile's 1000 ms" in cause
    assert last_a == 0.0  # the check ends with zero sent
