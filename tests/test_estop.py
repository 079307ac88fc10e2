"""The hardware emergency stop (hardware/estop.py) on gpiozero's mock pins: a
normally-closed contact to ground, a broken line is a stop, FAULT and zero current in
the next period, and a reset that waits for the release and never restarts motion."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from gpiozero.pins.mock import MockFactory

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.bench.faults import CONTACT_WAIT_S, fault_config
from qdd_appliance.config.app import load_config
from qdd_appliance.hardware.estop import GpioEstop
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.faults import Fault
from qdd_appliance.safety.states import ENERGISED, State

LINE = 17


@pytest.fixture
def factory() -> Iterator[MockFactory]:
    f = MockFactory()
    yield f
    f.close()


def test_the_line_reads_the_contact_and_a_broken_line_is_a_stop(factory: MockFactory
                                                                  ) -> None:
    stop = GpioEstop(LINE, pin_factory=factory)  # nothing drives the line: pulled up
    assert stop.pressed  # a cut wire, an unplugged connector: a stop
    pin = factory.pin(LINE)
    pin.drive_low()  # the normally-closed contact to ground
    assert not stop.pressed
    pin.drive_high()  # pressed: the contact opens
    assert stop.pressed
    pin.drive_low()
    assert not stop.pressed
    stop.close()


def test_pressed_in_contact_faults_at_zero_and_a_reset_waits_and_never_moves(
        factory: MockFactory) -> None:
    cfg = fault_config(load_config("configs/sim.toml", env={}))
    profile = load_profile(cfg.motor.profile)
    rig = configured_rig(cfg, profile, motion="none", seed=1, prefix="estop")
    stop = GpioEstop(LINE, pin_factory=factory)
    pin = factory.pin(LINE)
    pin.drive_low()
    app = rig.appliance(cfg, estop=stop)
    period = 1.0 / cfg.control.rate_hz
    t = rig.clock.now()

    def ticks(n: int) -> None:
        nonlocal t
        for _ in range(n):
            rig.clock.sleep_until(t := t + period)
            app.cycle(t, period)

    try:
        app.boot()
        while rig.clock.now() < CONTACT_WAIT_S and app.state is not State.IN_CONTACT:
            ticks(1)
        assert app.state is State.IN_CONTACT
        ticks(100)
        pin.drive_high()  # pressed
        ticks(1)
        assert app.state is State.FAULT and app.machine.faults & Fault.ESTOP
        assert app.motor.last_command_current_a == 0.0  # the very next command
        app.submit("reset")
        verdicts: list[str] = []
        app.submit("reset", reply=lambda v: verdicts.append(v.reason))
        ticks(5)
        assert app.state is State.FAULT
        assert any("emergency stop is still pressed" in r for r in verdicts)
        pin.drive_low()  # released
        app.submit("reset")
        ticks(5)
        assert app.state is State.STANDBY
        ticks(1000)  # a second: nothing restarts by itself
        assert app.state is State.STANDBY and app.state not in ENERGISED
        assert app.motor.last_command_current_a == 0.0
        pin.drive_high()
        verdicts.clear()
        app.submit("arm", reply=lambda v: verdicts.append(v.reason))
        ticks(2)
        assert app.state is not State.ARMED
    finally:
        stop.close()
        rig.close()
