"""The inter-process CAN bus, the FT300 link, and the appliance on a plant process.

Every peer here is a real child process holding the other end of the socket pair.
Nothing asserts a wall-clock time except that a timeout is not cut short.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import can
import pytest

from qdd_appliance.app.rig import appliance_on
from qdd_appliance.clock import MonotonicClock
from qdd_appliance.config.app import load_config
from qdd_appliance.errors import BusError
from qdd_appliance.hardware.bus import recv_frame, send_frame
from qdd_appliance.hardware.forcesample import ForceSample
from qdd_appliance.plant.ipcbus import FRAME, IpcBus, decode, socket_pair
from qdd_appliance.plant.ipcforce import ForceSender, IpcForceSource
from qdd_appliance.plant.process import PlantProcess
from qdd_appliance.protocol import CanFrame, make_zero_current
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.states import State

from .realtime import RELAXED

ROOT = Path(__file__).resolve().parent.parent

#: The peer: ``echo`` answers every frame with id + 1 and the data reversed, until the
#: bus closes; ``burst N`` sends N numbered frames, then exits; ``quiet S`` waits S
#: seconds and exits without a word; ``force N`` sends N FT300 samples, then exits.
PEER = """
import socket, struct, sys, time
import can
from qdd_appliance.plant.ipcbus import IpcBus
from qdd_appliance.plant.ipcforce import ForceSender
from qdd_appliance.hardware.forcesample import ForceSample
sock = socket.socket(fileno=int(sys.argv[1]))
mode, arg = sys.argv[2], float(sys.argv[3])
if mode == "force":
    sender = ForceSender(sock)
    sender.send(ForceSample(i, i + 0.01, i / 10) for i in range(int(arg)))
    sys.exit(0)
bus = IpcBus(sock)
if mode == "echo":
    try:
        while True:
            m = bus.recv(timeout=None)
            bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=bytes(m.data)[::-1],
                                 is_extended_id=m.is_extended_id, is_remote_frame=m.is_remote_frame,
                                 dlc=m.dlc), timeout=1.0)
    except can.CanOperationError:
        assert bus.peer_closed
elif mode == "burst":
    for i in range(int(arg)):
        bus.send(can.Message(arbitration_id=0x100 + i % 0x600, data=struct.pack("<I", i),
                             is_extended_id=i % 2 == 0), timeout=5.0)
elif mode == "quiet":
    time.sleep(arg)  # the behaviour under test: a peer that is alive and silent
bus.shutdown()
"""


class Peer:
    """A child process on the other end of a fresh socket pair."""

    def __init__(self, mode: str, arg: float = 0.0) -> None:
        mine, theirs = socket_pair()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
        self.proc = subprocess.Popen(
            [sys.executable, "-c", PEER, str(theirs.fileno()), mode, str(arg)],
            pass_fds=(theirs.fileno(),), env=env)
        theirs.close()
        self.sock = mine

    def finish(self) -> int:
        try:
            return self.proc.wait(timeout=20)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def echo() -> Iterator[tuple[IpcBus, Peer]]:
    peer = Peer("echo")
    bus = IpcBus(peer.sock)
    yield bus, peer
    bus.shutdown()
    peer.finish()


def test_frames_cross_both_ways_with_ids_dlc_data_and_timestamps(
        echo: tuple[IpcBus, Peer]) -> None:
    bus, peer = echo
    sent = [
        can.Message(arbitration_id=0x1FFF_FFFE, data=bytes(range(8)), is_extended_id=True),
        can.Message(arbitration_id=0x7FE, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x00000168, data=b"\x00\x00\x00\x00", is_extended_id=True),
        can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=4, is_extended_id=False),
    ]
    before = time.time()
    for m in sent:
        bus.send(m, timeout=1.0)
    got = [bus.recv(timeout=10.0) for _ in sent]
    after = time.time()
    for m, r in zip(sent, got, strict=True):
        assert r is not None
        assert r.arbitration_id == m.arbitration_id + 1
        assert r.is_extended_id == m.is_extended_id
        assert r.is_remote_frame == m.is_remote_frame
        assert r.dlc == m.dlc
        assert bytes(r.data) == (b"" if m.is_remote_frame else bytes(m.data)[::-1])
        assert before <= r.timestamp <= after
    assert bus.frames_sent == bus.frames_received == len(sent)
    bus.shutdown()  # the peer sees the close and exits cleanly
    assert peer.finish() == 0


def test_project_helpers_round_trip_frames(echo: tuple[IpcBus, Peer]) -> None:
    bus, _ = echo
    frame = make_zero_current(load_profile("ak60-6-servo"), 104)
    send_frame(bus, frame)
    got = recv_frame(bus, 10.0)
    assert got is not None
    assert got[0] == CanFrame(frame.arbitration_id + 1, frame.data[::-1], frame.is_extended)


def test_order_is_kept_and_the_close_is_seen() -> None:
    n = 3000  # more than the socket buffer holds: the peer waits for room
    peer = Peer("burst", n)
    bus = IpcBus(peer.sock)
    try:
        seen = []
        for _ in range(n):
            m = bus.recv(timeout=10.0)
            assert m is not None
            seen.append((int.from_bytes(m.data, "little"), m.is_extended_id))
        assert seen == [(i, i % 2 == 0) for i in range(n)]
        assert peer.finish() == 0
        for _ in range(2):  # the close is an error, every time, never a hang or a None
            with pytest.raises(can.CanOperationError, match="closed"):
                bus.recv(timeout=None)
        assert bus.peer_closed
        with pytest.raises(BusError, match="closed"):  # the project's boundary
            recv_frame(bus, 0.0)
        with pytest.raises(can.CanOperationError, match="closed"):
            bus.send(can.Message(arbitration_id=1, data=b"x", is_extended_id=False))
    finally:
        bus.shutdown()


def test_timeouts_are_honoured_and_zero_does_not_block() -> None:
    peer = Peer("quiet", 30.0)
    bus = IpcBus(peer.sock)
    try:
        assert bus.recv(timeout=0.0) is None
        t0 = time.monotonic()
        assert bus.recv(timeout=0.05) is None
        assert time.monotonic() - t0 >= 0.049  # not cut short (no upper bound asserted)
    finally:
        bus.shutdown()
        peer.proc.kill()
        peer.finish()


def test_a_peer_that_exits_wakes_a_blocked_recv() -> None:
    peer = Peer("quiet", 0.3)
    bus = IpcBus(peer.sock)
    outcome: list[BaseException | can.Message | None] = []

    def wait() -> None:
        try:
            outcome.append(bus.recv(timeout=None))
        except can.CanOperationError as exc:
            outcome.append(exc)

    waiter = threading.Thread(target=wait, daemon=True)
    waiter.start()
    waiter.join(timeout=20.0)
    try:
        assert not waiter.is_alive(), "recv(None) hung after the peer exited"
        assert isinstance(outcome[0], can.CanOperationError)
        assert "closed" in str(outcome[0])
        assert peer.finish() == 0
    finally:
        bus.shutdown()


def test_full_buffer_times_out_and_shutdown_is_idempotent() -> None:
    a, b = socket_pair()
    bus, other = IpcBus(a), IpcBus(b)
    msg = can.Message(arbitration_id=0x68, data=b"\x00" * 8, is_extended_id=True)
    with pytest.raises(can.CanOperationError, match="buffer full"):
        for _ in range(1_000_000):
            bus.send(msg, timeout=0.0)
    assert bus.frames_sent > 100
    bus.shutdown()
    bus.shutdown()
    with pytest.raises(can.CanOperationError, match="shut down"):
        bus.recv(0.0)
    with pytest.raises(can.CanOperationError, match="shut down"):
        bus.send(msg)
    for _ in range(bus.frames_sent):  # what was sent still arrives, then the close
        got = other.recv(timeout=0.0)
        assert got is not None and got.arbitration_id == 0x68 and got.data == msg.data
    with pytest.raises(can.CanOperationError, match="closed"):
        other.recv(0.0)
    other.shutdown()


def test_frames_that_are_not_classic_can_are_refused() -> None:
    a, b = socket_pair()
    bus = IpcBus(a)
    try:
        for bad in (can.Message(arbitration_id=1, data=bytes(12), is_fd=True),
                    can.Message(arbitration_id=0x800, data=b"", is_extended_id=False,
                                check=False),
                    can.Message(arbitration_id=0x2000_0000, data=b"", check=False)):
            with pytest.raises(can.CanOperationError):
                bus.send(bad)
        b.send(b"short")
        with pytest.raises(can.CanOperationError, match="not a frame"):
            bus.recv(0.0)
        with pytest.raises(can.CanOperationError, match="malformed"):
            decode(FRAME.pack(0.0, 1, 0, 9, bytes(8)))
    finally:
        bus.shutdown()
        b.close()


def test_force_samples_cross_in_order_then_the_source_goes_quiet() -> None:
    peer = Peer("force", 50)
    source = IpcForceSource(peer.sock)
    try:
        assert peer.finish() == 0
        got: list[ForceSample] = []
        for _ in range(3):
            got += source.poll()
        assert got == [ForceSample(i, i + 0.01, i / 10) for i in range(50)]
        assert source.peer_closed
        assert source.poll() == []  # a closed plant is a silent sensor, not an exception
    finally:
        source.close()


def test_force_sender_never_blocks_or_raises() -> None:
    a, b = socket_pair()
    sender = ForceSender(a)
    sender.send(ForceSample(0.0, 0.0, 1.0) for _ in range(100_000))
    assert sender.sent > 0 and sender.dropped > 0
    b.close()
    sender.send([ForceSample(0.0, 0.0, 1.0)] * 2)
    assert sender.peer_closed
    sender.close()


def test_the_appliance_reaches_contact_on_a_plant_process_and_ends_at_zero() -> None:
    # this test is about the transport and the states, not timing: a 200 Hz loop, and the
    # interlocks a stalled loop can trip at their bounds (tests/realtime.py), so a loaded
    # machine cannot trip them; the surface is close, so contact comes within a second
    overrides = [v for v in RELAXED if v != "--set"] + [
        "safety.force_limit_n=19.9", "safety.frozen_status_s=2.0", "safety.ft_disagree_s=2.0",
        "safety.boot_timeout_s=5.0", "control.rate_hz=200", "sim.motion=none",
        "sim.plant.surface_m=0.006"]
    cfg = load_config(ROOT / "configs" / "sim.toml", overrides=overrides)
    # a loaded machine (xdist's other worker, other users) may not fit 200 Hz's half
    # period: the boot then falls back to a slower rate rather than refusing to arm
    cfg = replace(cfg, control=replace(cfg.control, fallback_rates_hz=(100.0, 50.0)))
    profile = load_profile(cfg.motor.profile)
    clock = MonotonicClock()
    with PlantProcess(cfg, profile) as plant:
        app = appliance_on(cfg, profile, plant.bus, clock, plant.force)
        motor = app.motor
        reason = app.run(threading.Event(), duration_s=2.5)
    report = plant.report
    zero = make_zero_current(profile, cfg.motor.motor_id)
    states = [e.to_state for e in app.machine.events]
    assert reason == "duration reached", [e.line() for e in app.machine.events]
    assert State.IN_CONTACT in states
    assert State.FAULT not in states
    assert app.state is State.STANDBY
    assert motor.last_command == zero
    assert report is not None and report.error == ""
    assert report.last_received == zero  # the plant saw the zero-current frame last
    assert report.rx_valid > 0 and report.tx > 0
    assert plant.force.received > 0  # the fused feedback ran on the plant's FT300
    assert plant.exitcode == 0


def test_an_empty_poll_after_a_frame_loses_nothing_and_still_sees_the_close() -> None:
    """After a frame the bus polls before its next receive (an empty receive raises, and
    costs more): what comes later is still read, in order, and so is the peer's close."""
    a_sock, b_sock = socket_pair()
    a, b = IpcBus(a_sock, channel="a"), IpcBus(b_sock, channel="b")
    f_sock, g_sock = socket_pair()
    sender, source = ForceSender(f_sock), IpcForceSource(g_sock)
    try:
        one, two = CanFrame(0x2968, b"\x01", True), CanFrame(0x2968, b"\x02", True)
        a.send_frame_nowait(one)
        assert [b.recv_frame_nowait(), b.recv_frame_nowait()][1] is None
        a.send_frame_nowait(two)
        a.send_frame_nowait(one)
        got = [b.recv_frame_nowait(), b.recv_frame_nowait(), b.recv_frame_nowait()]
        assert [g[0] if g else None for g in got] == [two, one, None]
        assert source.poll() == []
        sender.send([ForceSample(1.0, 1.01, 4.5)])
        assert [s.force_n for s in source.poll()] == [4.5] and source.poll() == []
        a.shutdown()
        sender.close()
        with pytest.raises(can.CanOperationError):
            b.recv_frame_nowait()
        assert b.peer_closed
        assert source.poll() == [] and source.peer_closed
    finally:
        b.shutdown()
        source.close()
