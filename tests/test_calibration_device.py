"""The calibrations on the device path: configs/pi.toml (no virtual plant in-process) on
a virtual bus where a plant answers as the motor. The friction sweep needs only the
motor: the plant is stepped by the calibration's clock, in lockstep. The force per amp
runs in real time, the plant on its thread: the FT300 is the real driver reading an
emulator on a pty by its port name, which streams on the wall clock."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from qdd_appliance.calibration.characterize import RIGID_STOP
from qdd_appliance.calibration.device import force_per_amp_from_config, friction_from_config
from qdd_appliance.clock import LockstepClock
from qdd_appliance.config.app import load_config
from qdd_appliance.hardware.bus import BusConfig, open_bus
from qdd_appliance.plant.ft300_emulator import Ft300Emulator
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.sim import RealtimePlantThread, VirtualPlant
from qdd_appliance.protocol.profiles import load_profile

PROF = load_profile("ak60-6-servo")


def _device_config(channel: str, *sets: str) -> Any:
    return load_config("configs/pi.toml", env={}, overrides=[
        "bus.interface=virtual", f"bus.channel={channel}", *sets])


#: what the plant is stepped by hand after its thread stops: enough for the frames still
#: queued to arrive and the current loop to settle, far less than the firmware's 1 s
#: command timeout (which would zero the current by itself)
SETTLE_S = 0.01


@contextmanager
def _motor_plant(params: PlantParams) -> Iterator[tuple[str, VirtualPlant]]:
    """A plant answering as motor 104 on a fresh virtual channel, in real time. At the
    block's end its thread stops, and the frames still queued for it (the command sent
    last among them) are taken by stepping it SETTLE_S by hand: no waiting on the wall
    clock for the thread to take them."""
    channel = f"test-{uuid.uuid4().hex}"
    bus = open_bus(BusConfig("virtual", channel))
    plant = VirtualPlant(bus, PROF, motor_id=104, params=params, seed=1)
    try:
        with RealtimePlantThread(plant):
            yield channel, plant
        plant.advance_to(plant.now + SETTLE_S)
    finally:
        bus.shutdown()


def _at_zero(plant: VirtualPlant) -> bool:
    return abs(plant.state.current_a) < 0.05


@contextmanager
def _lockstep_plant(params: PlantParams) -> Iterator[tuple[str, VirtualPlant, LockstepClock]]:
    """A plant answering as motor 104 on a fresh virtual channel, stepped by the clock
    handed to the calibration."""
    channel = f"test-{uuid.uuid4().hex}"
    bus = open_bus(BusConfig("virtual", channel))
    plant = VirtualPlant(bus, PROF, motor_id=104, params=params, seed=1)
    clock = LockstepClock()
    clock.add_hook(plant.advance_to)
    try:
        yield channel, plant, clock
        plant.advance_to(plant.now + SETTLE_S)  # the frames sent last, taken
    finally:
        bus.shutdown()


def test_friction_on_the_device_path() -> None:
    p = PlantParams(surface_m=10.0)  # free, pointing down
    with _lockstep_plant(p) as (channel, plant, clock):
        got = friction_from_config(_device_config(channel, "ft300.enabled=false"), PROF,
                                   clock=clock)
    assert plant.now > 3.0  # the sweep ran on the plant's time
    assert _at_zero(plant), plant.state.current_a  # it left the motor at zero current
    assert got["virtual_plant"] is False
    assert got["gear_coulomb_n"] == pytest.approx(p.gearbox_coulomb_n, rel=0.06)
    assert got["friction_bias_n"] == pytest.approx(-p.gravity_n, rel=0.06)


def test_force_per_amp_on_the_device_path_reads_the_ft300_driver() -> None:
    p = PlantParams(**{**RIGID_STOP, "surface_m": 0.0025})  # 0.5 mm ahead of the start
    with _motor_plant(p) as (channel, plant):
        emu = Ft300Emulator(lambda t: plant.state.contact_n, seed=3).start()
        try:
            # the emulator is a Python thread: on this 2-core VM it can pause longer than
            # the device's 80 ms stall bound over a 23 s run, and the driver would
            # (rightly) stop the calibration; the bounds are the driver's own tests' business
            cfg = _device_config(channel, f"ft300.port={emu.port}", "ft300.stall_after_s=0.5",
                                 "ft300.invalid_after_s=1.0")
            # 0.5 s a step (5.5 s, not 23): the emulator's Fz is the plant's force, without
            # the sensor's noise, so 33 samples a step read the slope within about 1 %
            got = force_per_amp_from_config(cfg, PROF, hold_s=0.5)
        finally:
            emu.close()
    assert _at_zero(plant), plant.state.current_a
    assert got["virtual_plant"] is False
    assert got["force_per_amp_n_per_a"] == pytest.approx(p.force_per_amp, rel=0.03)
    assert emu.counters.start_commands == 1 and emu.counters.stop_commands == 1
