"""The spine's force-holding job, in lockstep on the virtual plant."""

from __future__ import annotations

import threading
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.appliance.core import Appliance
from qdd_appliance.clock import LockstepClock
from qdd_appliance.config.app import AppConfig, load_config
from qdd_appliance.estimation.kalman import Estimate
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.faults import Fault
from qdd_appliance.safety.states import State


def _setup(force_n: float = 5.0, motion: str = "breathing") -> tuple[
        AppConfig, Appliance, VirtualPlant, LockstepClock]:
    cfg = load_config("configs/sim.toml")
    cfg = replace(cfg, control=replace(cfg.control, force_n=force_n),
                  sim=replace(cfg.sim, motion=motion))
    rig = configured_rig(cfg, load_profile(cfg.motor.profile), prefix="app")
    return cfg, rig.appliance(cfg), rig.plant, rig.clock


@pytest.mark.parametrize("force_n", [2.5, 5.0, 10.0])
def test_holds_force_under_breathing(force_n: float) -> None:
    cfg, app, plant, _clock = _setup(force_n)
    log: list[tuple[float, float]] = []
    reason = app.run(threading.Event(), duration_s=11.0,
                     on_tick=lambda t: log.append((t, plant.state.contact_n)))
    assert reason == "duration reached"
    states = [ev.to_state for ev in app.machine.events]
    assert states == [State.STANDBY, State.STANDBY, State.ARMED, State.IN_CONTACT,
                      State.RELEASING, State.STANDBY]  # auto-arm waits for the FT300 once
    arr = np.array(log)
    held = arr[arr[:, 0] > 5.0, 1]  # breathing starts at 3 s; judge after it settles
    assert abs(held.mean() - force_n) < 0.3
    assert np.sqrt(np.mean((held - force_n) ** 2)) < 1.0
    assert held.max() < cfg.safety.force_limit_n
    # every exit path leaves zero current as the last command
    assert app.motor.last_command is not None
    assert app.motor.last_command.data == b"\x00\x00\x00\x00"


def test_stop_event_ends_at_zero_current() -> None:
    _, app, plant, clock = _setup()
    stop = threading.Event()

    def on_tick(t: float) -> None:
        if t > 4.0:
            stop.set()

    assert app.run(stop, on_tick=on_tick) == "stopped by operator"
    assert app.motor.last_command_current_a == 0.0
    for _ in range(5):
        clock.advance(0.001)
    assert abs(plant.state.current_a) < 0.05


def test_force_over_limit_trips_to_zero() -> None:
    _cfg, app, plant, _clock = _setup()
    inner = app.controller

    class Runaway:
        """A controller bug: full current after 4 s."""

        name = "runaway"

        def start(self, output_a: float, setpoint_n: float, est: Estimate) -> None:
            inner.start(output_a, setpoint_n, est)

        def step(self, setpoint_n: float, est: Estimate, dt: float) -> float:
            return 6.0 if est.t > 4.0 else inner.step(setpoint_n, est, dt)

    app.controller = Runaway()
    peak = [0.0]
    reason = app.run(threading.Event(), duration_s=8.0,
                     on_tick=lambda t: peak.__setitem__(0, max(peak[0], plant.state.contact_n)))
    assert app.state is State.FAULT
    assert app.machine.faults & Fault.FORCE_LIMIT
    assert "limit" in reason
    assert app.motor.last_command_current_a == 0.0
    assert peak[0] < 15.0, peak  # the stopping bound tripped before the force got there


def test_exception_in_the_loop_still_zeroes() -> None:
    _, app, _plant, _clock = _setup()

    def boom(t: float) -> None:
        if t > 3.0:
            raise RuntimeError("a bug somewhere in the tick")

    with pytest.raises(RuntimeError):
        app.run(threading.Event(), on_tick=boom)
    assert app.motor.last_command is not None
    assert app.motor.last_command.data == b"\x00\x00\x00\x00"


def test_bus_loss_trips_and_firmware_timeout_stops_motor() -> None:
    _, app, plant, clock = _setup()

    def cut(t: float) -> None:
        if t > 3.5:
            app.motor.bus.shutdown()

    reason = app.run(threading.Event(), on_tick=cut)
    assert app.state is State.FAULT and app.machine.faults & Fault.BUS_ERROR, reason
    assert abs(plant.state.current_a) > 0.0  # the motor still holds the last command...
    for _ in range(1100):
        clock.advance(0.001)
    assert abs(plant.state.current_a) < 0.01  # ...until its 1 s command timeout
    assert plant.firmware.counters.timeouts == 1


@pytest.mark.parametrize("where", ["estimator", "controller", "force source", "interlocks",
                                   "state machine"])
def test_an_exception_in_any_module_still_ends_at_zero_current(where: str) -> None:
    _, app, plant, clock = _setup()

    def boom(*_args: object, **_kwargs: object) -> object:
        if clock.now() > 3.0:
            raise RuntimeError(f"a bug in the {where}")
        return real(*_args, **_kwargs)

    if where == "controller":  # a slotted dataclass: wrap it instead of patching it

        class Broken:
            name = "broken"

            def __init__(self, inner: Any) -> None:
                self.start, self.step = inner.start, inner.step

        app.controller = Broken(app.controller)  # type: ignore[assignment]
    target, name = {"estimator": (app.estimator, "estimate"),
                    "controller": (app.controller, "step"),
                    "force source": (app.force_source, "poll"),
                    "interlocks": (app.interlocks, "assess"),
                    "state machine": (app.machine, "context")}[where]
    real = getattr(target, name)
    setattr(target, name, boom)
    with pytest.raises(RuntimeError, match=where):
        app.run(threading.Event(), duration_s=6.0)
    assert app.state is State.FAULT and app.machine.faults & Fault.SOFTWARE
    assert app.motor.last_command is not None
    assert app.motor.last_command.data == b"\x00\x00\x00\x00"
    for _ in range(3):
        clock.advance(0.001)
    assert abs(plant.state.current_a) < 0.05


@pytest.mark.parametrize("feedback", ["fused", "sensorless"])
def test_the_damping_headroom_needs_the_ft300_and_the_dither_does_not(feedback: str) -> None:
    """Fused: current beyond max_current_a up to transient_current_a, as the damping takes
    it, and no dither. Sensorless: the plain limit, and the dither in contact."""
    cfg = load_config("configs/sim.toml")
    cfg = replace(cfg, control=replace(cfg.control, feedback=feedback))
    with configured_rig(cfg, load_profile(cfg.motor.profile), prefix="app") as rig:
        app = rig.appliance(cfg)
        fused = feedback == "fused"
        assert app._max_a == 6.0
        assert app._peak_a == (10.0 if fused else 6.0)
        assert app._dither.active is not fused
