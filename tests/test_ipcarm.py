"""The travel centring's requests to the simulated arm in the plant's own process
(plant/ipcarm.py, plant/process.py): the channel, the appliance's end wired to the
centring, and the child's arm moving the base on a request."""

from __future__ import annotations

import time
from pathlib import Path
from typing import cast

from qdd_appliance.app.rig import wire_centring_to_process
from qdd_appliance.appliance.centring import CentringWatch
from qdd_appliance.appliance.core import Appliance
from qdd_appliance.config.app import load_config
from qdd_appliance.control.centring import URGENCY_ADVISORY, CentringParams, CentringRequest
from qdd_appliance.plant.centringarm import CentringArm
from qdd_appliance.plant.ipcarm import (
    REQUEST,
    ArmRequest,
    ArmRequestReceiver,
    ArmRequestSender,
)
from qdd_appliance.plant.ipcbus import IpcBus, socket_pair
from qdd_appliance.plant.ipcforce import ForceSender
from qdd_appliance.plant.process import PlantProcess, _Stepper
from qdd_appliance.plant.simulation import make_plant
from qdd_appliance.protocol.profiles import load_profile

from .waiting import wait_for

ROOT = Path(__file__).resolve().parent.parent


def test_requests_cross_in_order_bad_ones_are_dropped_and_nothing_blocks() -> None:
    a, b = socket_pair()
    sender, receiver = ArmRequestSender(a), ArmRequestReceiver(b)
    try:
        sender.send(1, 0.002, 1)
        sender.send(2, -0.0035, 2)
        sender.send(3, float("nan"), 1)  # not a distance: dropped here, never sent
        sender.send(-1, 0.001, 1)
        a.send(b"\x00" * (REQUEST.size - 1))  # not a request: counted at the arm
        sender.send(4, 0.0, 0)
        assert receiver.poll() == [ArmRequest(1, 0.002, 1), ArmRequest(2, -0.0035, 2),
                                   ArmRequest(4, 0.0, 0)]
        assert (sender.sent, sender.dropped, receiver.malformed) == (3, 2, 1)
        for i in range(20_000):  # nobody reads: the buffer fills, the sender drops
            sender.send(i, 0.001, 1)
        assert sender.dropped > 2
        b.close()
        sender.send(5, 0.001, 1)
        assert sender.peer_closed and receiver.poll() == []
    finally:
        sender.close()


def test_the_appliance_s_centring_requests_go_to_the_channel() -> None:
    a, b = socket_pair()
    sender, receiver = ArmRequestSender(a), ArmRequestReceiver(b)
    try:
        watch = CentringWatch(CentringParams(enabled=True), 1000.0)

        class _App:  # the one attribute wiring reads
            centring = watch

        assert wire_centring_to_process(cast(Appliance, _App()), sender)
        for listener in watch.listeners:  # as the watch hands on a request
            listener(CentringRequest(1.5, 7, 0.003, URGENCY_ADVISORY, 0.010, 0.049))
        assert receiver.poll() == [ArmRequest(7, 0.003, URGENCY_ADVISORY)]

        class _Off:
            centring = None

        assert not wire_centring_to_process(cast(Appliance, _Off()), sender)
    finally:
        sender.close()
        receiver.close()


def test_the_plant_process_arm_moves_the_base_on_a_request() -> None:
    cfg = load_config(ROOT / "configs" / "sim.toml",
                      overrides=["centring.enabled=true", "sim.motion=none"])
    profile = load_profile(cfg.motor.profile)
    with PlantProcess(cfg, profile) as plant:
        sent = time.monotonic()
        plant.arm_requests.send(1, 0.002, URGENCY_ADVISORY)
        newest: list[float] = [0.0]

        def plant_time_past_the_arm_s_delay() -> bool:  # the FT300's stamps: plant time
            newest.extend(s.t_measured for s in plant.force.poll())
            return max(newest) > sent + 0.3

        wait_for(plant_time_past_the_arm_s_delay, what="0.3 s of plant time")
    report = plant.report
    assert report is not None and report.error == ""
    assert report.arm_requests == 1
    assert 0.0 < report.arm_offset_m < 0.002  # moving toward the tissue, not there yet


def test_the_child_hands_requests_to_its_arm_only_when_one_is_hung() -> None:
    cfg = load_config(ROOT / "configs" / "sim.toml", overrides=["sim.motion=none"])
    profile = load_profile(cfg.motor.profile)
    can_host, can_plant = socket_pair()
    force_plant, force_host = socket_pair()
    arm_host, arm_plant = socket_pair()
    bus = IpcBus(can_plant, channel="test")
    sender, receiver = ArmRequestSender(arm_host), ArmRequestReceiver(arm_plant)
    try:
        plant = make_plant(cfg, bus, profile)
        stepper = _Stepper(plant, bus, ForceSender(force_plant), 1e-3, receiver)
        sender.send(1, 0.002, URGENCY_ADVISORY)
        stepper.take_arm_requests()  # no arm hung ([centring] off): left unread
        assert stepper.arm_requests == 0 and receiver.received == 0
        plant.arm = arm = CentringArm()
        stepper.take_arm_requests()
        assert stepper.arm_requests == 1
        for i in range(1, 501):  # 0.5 s, stepped as the child steps it (1 ms)
            plant.advance_to(i * 1e-3)
        assert arm.requests == 1 and 0.0 < arm.offset_m < 0.002
    finally:
        for end in (can_host, force_host):
            end.close()
        bus.shutdown()
        sender.close()
        receiver.close()
