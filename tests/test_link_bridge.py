"""The UDP bridge: a fake appliance on zenoh, a ground station on 127.0.0.1 UDP, and
MAVProxy from PyPI connected through ``qdd bridge udp``."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as stock

from qdd_appliance.control.forceprofile import ForceProfile, Hold, Ramp
from qdd_appliance.errors import LinkError
from qdd_appliance.link import builders, frames, profilewire
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.bridge import UdpBridge, parse_hostport
from qdd_appliance.link.station.operator import Operator

from .linkfake import FakeAppliance, Loopback, fake_appliance, loopback
from .linkrig import linked_appliance
from .waiting import WAIT_S, wait_for

MAVPROXY_WAIT_S = 25.0
#: Checked headless here (1.8.75); the bound keeps CI on a release line that is known to run.
MAVPROXY_REQUIREMENT = "MAVProxy>=1.8.75,<1.9"


@pytest.fixture(scope="module")
def lb() -> Iterator[Loopback]:
    with loopback() as lb:
        yield lb


@contextlib.contextmanager
def ground_station() -> Iterator[socket.socket]:
    """A UDP socket on 127.0.0.1, as QGroundControl's 14550 listener would be."""
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(0.2)
    try:
        yield gcs
    finally:
        gcs.close()


@contextlib.contextmanager
def bridged(lb: Loopback, device: str, port: int) -> Iterator[UdpBridge]:
    with Operator(lb.link(), name=f"bridge-{device}", passive=True) as op, \
            UdpBridge(op.session, device, "127.0.0.1", port) as br:
        # the bridge's publisher sees the appliance's command subscriber; its own
        # subscriptions reaching the appliance each test proves by a frame received
        wait_for(br.reaches_appliance, what="the appliance's command subscriber")
        yield br


def _receive(gcs: socket.socket, want: str, timeout: float = WAIT_S,
             poke: FakeAppliance | None = None) -> tuple[stock.MAVLink_message, bytes]:
    """The first ``want`` message the ground station gets (decoded by stock pymavlink)."""
    parser = stock.MAVLink(None)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if poke is not None:
            poke.publish_status()
        try:
            data, _ = gcs.recvfrom(65535)
        except TimeoutError:
            continue
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == want:
                return m, data
    raise AssertionError(f"the ground station never got {want}")


def test_parse_hostport() -> None:
    assert parse_hostport("127.0.0.1:14551") == ("127.0.0.1", 14551)
    assert parse_hostport("localhost") == ("localhost", 14550)
    assert parse_hostport("[::1]:9") == ("::1", 9)
    for bad in ("127.0.0.1:0", "127.0.0.1:x", ":14550", "h:70000"):
        with pytest.raises(LinkError):
            parse_hostport(bad)


def test_frames_cross_both_ways_and_others_are_dropped(lb: Loopback) -> None:
    with fake_appliance(lb, "bridged") as app, ground_station() as gcs, \
            bridged(lb, app.device, gcs.getsockname()[1]) as br:
        assert br.local_address[0] == "127.0.0.1"
        assert br.peer_address == gcs.getsockname()
        hb, data = _receive(gcs, "HEARTBEAT", poke=app)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 25)
        assert hb.autopilot == mav2.MAV_AUTOPILOT_INVALID
        assert frames.MavCodec(2, 1).parse(data)[0].get_type() == "HEARTBEAT"  # verbatim
        # the ground station answers: a command, a parameter request, its heartbeat,
        # a message the appliance does not take, and garbage
        mav = stock.MAVLink(None, srcSystem=255, srcComponent=230)
        cmd = builders.command_long(mav2.MAV_CMD_QDD_ARM, target_system=1, target_component=25,
                                  expires_at=time.time() + 10, request_id=77)
        out = [cmd.pack(mav), mav2.MAVLink_param_request_list_message(1, 25).pack(mav),
               stock.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav),
               stock.MAVLink_request_data_stream_message(1, 25, 0, 4, 1).pack(mav),
               b"\x00garbage\xfd\x09\x00"]
        for frame in out:
            gcs.sendto(frame, br.local_address)
        ack, _ = _receive(gcs, "COMMAND_ACK")
        assert (ack.command, ack.result, ack.result_param2) == (
            mav2.MAV_CMD_QDD_ARM, mav2.MAV_RESULT_ACCEPTED, 77)
        _receive(gcs, "PARAM_VALUE")
        wait_for(lambda: app.seen.heartbeats, what="the GCS heartbeat")
        assert app.seen.heartbeats[0].get_srcComponent() == 230
        assert [c.command for c in app.seen.commands] == [mav2.MAV_CMD_QDD_ARM]
        assert app.seen.commands[0].get_srcSystem() == 255  # the GCS's own ids, verbatim
        s = br.stats()
        assert s.from_udp == 5 and s.forwarded == 3
        assert s.dropped == {"REQUEST_DATA_STREAM": 1} and s.to_udp >= 3


def test_only_the_given_peer_is_heard(lb: Loopback) -> None:
    with fake_appliance(lb, "fenced") as app, ground_station() as gcs, \
            ground_station() as stranger, bridged(lb, app.device, gcs.getsockname()[1]) as br:
        mav = stock.MAVLink(None, srcSystem=200, srcComponent=1)
        cmd = builders.command_long(mav2.MAV_CMD_QDD_ESTOP, target_system=1, target_component=25,
                                  expires_at=None, request_id=5)
        # not HOST:PORT: no socket takes it, and the kernel answers "port unreachable",
        # which the stranger (connected to the bridge's address) gets as a refusal
        stranger.connect(br.local_address)
        stranger.settimeout(WAIT_S)
        stranger.send(cmd.pack(mav))
        with pytest.raises(ConnectionRefusedError):
            stranger.recv(65535)
        gcs.sendto(mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav), br.local_address)
        wait_for(lambda: app.seen.heartbeats, what="the GCS heartbeat")
        assert app.seen.commands == [] and br.stats().from_udp == 1


def test_an_absent_ground_station_is_counted_not_fatal(lb: Loopback) -> None:
    with ground_station() as gone:
        port = gone.getsockname()[1]  # closed again: nobody listens there
    # it keeps publishing (20 Hz): the first may precede the bridge's subscriptions
    with fake_appliance(lb, "lonely", rate_hz=20.0) as app, \
            bridged(lb, app.device, port) as br:
        wait_for(lambda: br.stats().to_udp + br.stats().to_udp_failed >= 10,
                 what="ten frames handled")
        wait_for(lambda: br.stats().refused >= 1, what="a refusal counted")


# -- MAVProxy ------------------------------------------------------------------

def _ensure_mavproxy() -> None:
    """MAVProxy from PyPI into this venv if it is missing.

    ``--no-deps``: what MAVProxy needs headless (pymavlink, pyserial, numpy) is
    already here; its full requirements pull in opencv, vtk and more (~30 s).
    """
    if importlib.util.find_spec("MAVProxy") is not None:
        return
    done = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                           MAVPROXY_REQUIREMENT], capture_output=True, text=True, timeout=180)
    if done.returncode != 0 or importlib.util.find_spec("MAVProxy") is None:
        pytest.skip(f"cannot install MAVProxy from PyPI: {done.stderr.strip()[-300:]}")


def _bridge_argv() -> list[str]:
    """``qdd bridge`` when cli.py registers it, else the same command on its own."""
    from qdd_appliance.cli.main import main

    if "bridge" in main.commands:
        return [sys.executable, "-m", "qdd_appliance", "bridge"]
    return [sys.executable, "-m", "qdd_appliance.cli.link", "bridge"]


def test_mavproxy_sees_the_heartbeat_through_qdd_bridge_udp(tmp_path: Path) -> None:
    """The real appliance (LinkService on the virtual plant) -> zenoh -> ``qdd bridge udp``
    (a separate process) -> UDP -> MAVProxy (``udpin``, headless), and back."""
    _ensure_mavproxy()
    with ground_station() as probe:
        port = probe.getsockname()[1]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    mavproxy = subprocess.Popen(
        [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
         "--non-interactive", "--no-state"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=_read_lines, args=(mavproxy, lines), daemon=True).start()
    with linked_appliance() as rig:
        bridge = subprocess.Popen(
            [*_bridge_argv(), "udp", f"127.0.0.1:{port}", "--device", rig.device,
             "--connect", rig.endpoint, "--duration", str(MAVPROXY_WAIT_S)],
            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)

        def detected() -> bool:
            assert bridge.poll() is None, "the bridge died:\n" + _output(bridge)
            return any("Detected vehicle 1:25" in ln for ln in lines)

        try:
            wait_for(detected, MAVPROXY_WAIT_S, lambda: "MAVProxy to see the heartbeat:\n"
                     + "".join(lines) + _output(bridge))
            # and back: MAVProxy's frames (its GCS heartbeat among them) reach the service
            wait_for(lambda: rig.service.stats().codec.accepted > 0,
                     what="MAVProxy's frames at the appliance")
        finally:
            for proc in (bridge, mavproxy):
                proc.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(5.0)
                if proc.poll() is None:
                    proc.kill()
    out = _output(bridge)
    assert bridge.returncode == 0, out
    assert f"bridging {rig.device} <-> udp 127.0.0.1:{port}" in out
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["to_udp"] > 0 and stats["forwarded"] > 0


def _read_lines(proc: subprocess.Popen[str], lines: list[str]) -> None:
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line)


def _output(proc: subprocess.Popen[str]) -> str:
    if proc.poll() is None or proc.stdout is None:
        return ""
    return proc.stdout.read()


def _ack(gcs: socket.socket, command: int) -> mav2.MAVLink_command_ack_message:
    """The ground station's first COMMAND_ACK for ``command`` (the project's dialect)."""
    codec = frames.MavCodec(255, 230)
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        try:
            data = gcs.recv(65535)
        except TimeoutError:
            continue
        for m in codec.parse(data):
            if isinstance(m, mav2.MAVLink_command_ack_message) and m.command == command:
                return m
    raise AssertionError(f"the ground station never got the COMMAND_ACK of {command}")


def test_a_ground_station_behind_the_bridge_uploads_and_plays_a_profile() -> None:
    """QDD_FORCE_PROFILE_ITEMs cross to the real appliance; its own checks still apply
    (a wrong CRC is refused, naming it), and a right one loads the profile."""
    ramp = ForceProfile(5.0, (Hold(0.1), Ramp(7.0, 0.5)), name="ramp")
    with linked_appliance() as la, ground_station() as gcs, \
            Operator(LinkConfig(connect=(la.endpoint,)), name="br", passive=True) as op, \
            UdpBridge(op.session, la.device, "127.0.0.1", gcs.getsockname()[1]) as br:
        gcs.connect(br.local_address)
        wait_for(br.reaches_appliance, what="the appliance's command subscriber")
        mav = mav2.MAVLink(None, srcSystem=255, srcComponent=230)
        for pid, wrong in ((41, 0x5A5A), (42, 0)):
            items = profilewire.encode(ramp, pid, target_system=1, target_component=25)
            crc = profilewire.items_crc(items) ^ wrong
            for item in items:
                gcs.send(item.pack(mav))
            play = builders.command_long(
                mav2.MAV_CMD_QDD_PLAY_PROFILE, target_system=1, target_component=25,
                expires_at=time.time() + 10, request_id=pid, params=(pid, crc))
            gcs.send(play.pack(mav))
            ack = _ack(gcs, mav2.MAV_CMD_QDD_PLAY_PROFILE)
            assert ack.result_param2 == pid
            if wrong:
                assert ack.result == mav2.MAV_RESULT_DENIED
                assert la.app.force_profile is None
            else:
                assert ack.result == mav2.MAV_RESULT_ACCEPTED
        player = la.app.force_profile
        assert player is not None and player.profile.name == "42"
        assert player.profile.duration_s == pytest.approx(ramp.duration_s)
        s = br.stats()
    assert s.dropped == {} and s.forwarded == 2 * (len(items) + 1)
