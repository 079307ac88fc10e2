"""The device-facing commands: safe-stop, status, run without the plant, sd_notify, can dump."""

from __future__ import annotations

import json
import os
import socket
import sys
import threading
import uuid
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from qdd_appliance.app.forcesource import SENSORLESS_KT_WARNING
from qdd_appliance.app.heartbeat import Heartbeat
from qdd_appliance.app.runner import RunOptions, run_session
from qdd_appliance.app.sdnotify import Notifier
from qdd_appliance.appliance.core import Appliance, NoForceSensor
from qdd_appliance.config.app import load_config
from qdd_appliance.errors import BusError
from qdd_appliance.hardware.bus import BusConfig, open_bus
from qdd_appliance.hardware.ft300 import Ft300
from qdd_appliance.hardware.safestop import safe_stop
from qdd_appliance.plant.ft300_emulator import Ft300Emulator
from qdd_appliance.plant.sim import RealtimePlantThread, VirtualPlant
from qdd_appliance.protocol import CanFrame, MotorStatus
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.states import State

from .clirun import Ran, qdd

ROOT = Path(__file__).resolve().parent.parent
QDD = [sys.executable, "-m", "qdd_appliance"]
PROF = load_profile("ak60-6-servo")
ZERO = CanFrame(0x168, b"\x00\x00\x00\x00", True)
#: The Pi config with the bus moved onto python-can's virtual bus (no motor on it).
VIRTUAL_PI = ["--config", "configs/pi.toml", "--set", "bus.interface=virtual",
              "--set", "bus.channel=qdd-no-motor"]


def _qdd(*args: str, env: dict[str, str] | None = None) -> Ran:
    return qdd(*args, env=env)  # in-process (tests/clirun.py)


def _channel() -> str:
    return f"test-{uuid.uuid4().hex}"


# --- safe-stop -------------------------------------------------------------------------


def test_safe_stop_sends_zero_current_frames_another_bus_sees() -> None:
    cfg = BusConfig("virtual", _channel())
    listener = open_bus(cfg)
    pauses: list[float] = []
    try:
        assert safe_stop(cfg, PROF, 104, sleep=pauses.append) == 3
        got = [listener.recv(timeout=1.0) for _ in range(3)]
        assert listener.recv(timeout=0.05) is None
    finally:
        listener.shutdown()
    assert all(m is not None for m in got)
    frames = [CanFrame(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in got if m]
    assert frames == [ZERO] * 3
    assert pauses == [0.01, 0.01]  # 3 frames, 10 ms apart


def test_safe_stop_uses_the_profile_zero_for_mit() -> None:
    mit = load_profile("ak60-6-mit-v1")
    cfg = BusConfig("virtual", _channel())
    listener = open_bus(cfg)
    try:
        assert safe_stop(cfg, mit, 1, frames=1) == 1
        msg = listener.recv(timeout=1.0)
    finally:
        listener.shutdown()
    assert msg is not None and msg.arbitration_id == 0x001 and not msg.is_extended_id


def test_safe_stop_on_an_unusable_bus_raises_bus_error() -> None:
    with pytest.raises(BusError, match="nope0"):
        safe_stop(BusConfig("socketcan", "nope0"), PROF, 104)


def test_safe_stop_cli_exit_codes() -> None:
    ok = _qdd("safe-stop")
    assert ok.returncode == 0, ok.stderr
    assert "3/3 zero-current frames sent to motor 104 on virtual:qdd-sim" in ok.stdout
    dead = _qdd("safe-stop", "--set", "bus.interface=socketcan", "--set", "bus.channel=nope0",
                "--set", "sim.enabled=false")
    assert dead.returncode == 3
    assert "nope0" in dead.stderr


def test_safe_stop_stops_despite_problems_outside_bus_and_motor() -> None:
    r = _qdd("safe-stop", "--set", "safety.force_limit_n=30")
    assert r.returncode == 0
    assert "warning (ignored): --set:safety.force_limit_n" in r.stderr
    bad_bus = _qdd("safe-stop", "--set", "motor.id=999")
    assert bad_bus.returncode == 2
    assert "motor.id" in bad_bus.stderr


# --- status ----------------------------------------------------------------------------


def test_status_on_sim_reads_the_in_process_plant() -> None:
    r = _qdd("status", "--json")
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)
    assert st["motor_id"] == 104 and st["error_code"] == 0 and st["error"] == "none"
    assert st["position_mm"] == pytest.approx(2.0, abs=0.3)  # the plant starts at 2 mm
    assert st["temperature_c"] == pytest.approx(25.0, abs=1.0)
    assert st["queried_with_zero_current"] is True  # query-reply firmware: it had to ask
    text = _qdd("status")
    assert text.returncode == 0
    for word in ("position", "speed", "current", "temperature", "error"):
        assert word in text.stdout


def test_status_without_a_motor_is_a_status_timeout() -> None:
    r = _qdd("status", *VIRTUAL_PI)
    assert r.returncode == 1
    assert "motor 104" in r.stderr and "did not answer" in r.stderr


# --- run on the device (no virtual plant) ----------------------------------------------


def test_device_run_without_ft300_goes_sensorless_and_is_not_refused() -> None:
    r = _qdd("run", *VIRTUAL_PI, "--set", "ft300.enabled=false", "--duration", "1", "-q")
    assert "sensorless" in r.stderr
    assert "no force source" not in r.stderr
    # nothing answers on this bus: the self-test fails, FAULT, at zero current
    assert r.returncode == 1, r.stderr
    assert "BOOT -> FAULT: self-test failed: motor 104 did not answer" in r.stderr
    assert "last frame on the bus: 00000168 [4] 00 00 00 00" in r.stderr


def test_device_run_with_a_missing_ft300_port_is_a_device_error() -> None:
    r = _qdd("run", *VIRTUAL_PI, "--set", "ft300.port=/nonexistent/ttyUSB9", "--duration", "1")
    assert r.returncode == 3
    assert "/nonexistent/ttyUSB9" in r.stderr


class Capture:
    """An observer that keeps the appliance for the test to look at."""

    def __init__(self) -> None:
        self.app: Appliance | None = None
        self.ticks = 0

    def attach(self, app: Appliance) -> None:
        self.app = app

    def on_tick(self, now: float) -> None:
        self.ticks += 1

    def flush(self) -> None:
        pass


def _device_config(channel: str, *sets: str) -> Any:
    # the link on this worker's port (tests/conftest.py), not pi.toml's 7447: that one is
    # the whole machine's, and tests/test_link_default.py may hold it meanwhile
    env = {"QDD_LINK_LISTEN": os.environ["QDD_LINK_LISTEN"]}
    return load_config("configs/pi.toml", env=env, overrides=[
        "bus.interface=virtual", f"bus.channel={channel}", *sets])


def _plant_on(channel: str) -> tuple[VirtualPlant, Any]:
    bus = open_bus(BusConfig("virtual", channel))
    return VirtualPlant(bus, PROF, motor_id=104, seed=1), bus


def test_device_run_reads_the_ft300_on_its_serial_port() -> None:
    """pi.toml on a virtual bus: a plant answers as the motor; an FT300 emulator on a pty
    reports the plant's contact force; the appliance opens it by its port name."""
    channel = _channel()
    plant, plant_bus = _plant_on(channel)
    emu = Ft300Emulator(lambda t: plant.state.contact_n, seed=3).start()
    capture = Capture()
    try:
        cfg = _device_config(channel, f"ft300.port={emu.port}")
        with RealtimePlantThread(plant):
            result = run_session(cfg, PROF, RunOptions(duration_s=1.5), threading.Event(),
                                 observers=[capture])
    finally:
        emu.close()
        plant_bus.shutdown()
    app = capture.app
    assert app is not None and capture.ticks > 0
    assert isinstance(app.force_source, Ft300)
    assert app.cfg.control.feedback == "fused"
    assert app.force_source.counters.frames_good > 0
    assert emu.counters.start_commands == 1 and emu.counters.stop_commands == 1
    assert result.last_command == ZERO
    assert result.reason


def test_device_run_without_ft300_uses_no_sensor() -> None:
    channel = _channel()
    plant, plant_bus = _plant_on(channel)
    capture = Capture()
    notes: list[str] = []
    try:
        cfg = _device_config(channel, "ft300.enabled=false")
        with RealtimePlantThread(plant):
            result = run_session(cfg, PROF, RunOptions(duration_s=0.5), threading.Event(),
                                 observers=[capture], say=notes.append)
    finally:
        plant_bus.shutdown()
    assert capture.app is not None, (result.reason, notes)
    assert isinstance(capture.app.force_source, NoForceSensor)
    assert capture.app.cfg.control.feedback == "sensorless"
    assert any("sensorless" in n for n in notes)
    assert SENSORLESS_KT_WARNING in notes  # the profile's K_t: said, not refused
    assert result.last_command == ZERO
    notes.clear()
    measured = replace(cfg, model=replace(cfg.model, torque_constant_nm_per_a=0.078))
    run_session(measured, PROF, RunOptions(duration_s=0.05), threading.Event(),
                say=notes.append)
    assert SENSORLESS_KT_WARNING not in notes


def test_lockstep_needs_the_virtual_plant() -> None:
    r = _qdd("run", *VIRTUAL_PI, "--lockstep", "--duration", "1")
    assert r.returncode == 2
    assert "sim.enabled" in r.stderr


# --- sd_notify ---------------------------------------------------------------------------


@pytest.fixture
def notify_socket(tmp_path: Path) -> Any:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(tmp_path / "notify"))
    sock.settimeout(0.2)
    yield sock, str(tmp_path / "notify")
    sock.close()


def _collect(sock: socket.socket, done: threading.Event, got: list[str]) -> None:
    """Every datagram, until ``done`` is set and the socket is empty (read as they come:
    a unix datagram queue holds only so many)."""
    while True:
        try:
            got.append(sock.recv(4096).decode())
        except TimeoutError:
            if done.is_set():
                return


def test_run_notifies_systemd_ready_watchdog_stopping(notify_socket: Any) -> None:
    """In-process (CliRunner with systemd's variables): the notifications are the point,
    not the process."""
    sock, path = notify_socket
    got: list[str] = []
    done = threading.Event()
    reader = threading.Thread(target=_collect, args=(sock, done, got), daemon=True)
    reader.start()
    try:
        r = _qdd("run", "--lockstep", "--duration", "3", "-q",
                 env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"})
    finally:
        done.set()
        reader.join(timeout=10.0)
    assert not reader.is_alive()
    assert r.returncode == 0, r.stderr
    assert got.count("READY=1") == 1
    ready = got.index("READY=1")
    assert "WATCHDOG=1" in got[ready:] and "WATCHDOG=1" not in got[:ready]
    assert any(m.startswith("STATUS=") for m in got)
    assert got[-1] == "STOPPING=1"
    assert got[-2] == "STATUS=stopped: duration reached"


def _stub_app(state: State = State.ARMED, status: bool = True, age: float = 0.0) -> Any:
    st = MotorStatus(104, 0.0, 0.0, 0.0, 25.0, 0) if status else None
    motor = SimpleNamespace(last_status=st, status_age=lambda: age)
    interlocks = SimpleNamespace(status_timeout_s=0.05)
    return SimpleNamespace(state=state, motor=motor, interlocks=interlocks, snapshot=None,
                           exit_on_fault=True)


def test_heartbeat_pings_only_while_the_loop_is_healthy(notify_socket: Any) -> None:
    sock, path = notify_socket
    now = [0.0]
    notifier = Notifier(os.fsencode(path), watchdog_usec=100_000)  # ping every 50 ms
    hb = Heartbeat(notifier, status_every_s=10.0, clock=lambda: now[0])
    app = _stub_app(status=False)
    hb.attach(app)
    hb.on_tick(0.0)  # no status from the motor yet: not ready, no ping
    assert notifier.sent == 0
    app.motor.last_status = MotorStatus(104, 0.0, 0.0, 0.0, 25.0, 0)
    hb.on_tick(0.0)
    assert [sock.recv(100) for _ in range(3)] == [b"READY=1", b"WATCHDOG=1", b"STATUS=running"]
    now[0] = 0.03
    hb.on_tick(0.0)  # rate limited
    now[0] = 0.06
    hb.on_tick(0.0)
    assert sock.recv(100) == b"WATCHDOG=1"
    now[0] = 0.2
    app.motor.status_age = lambda: 0.5  # the motor went quiet
    hb.on_tick(0.0)
    app.motor.status_age = lambda: 0.0
    app.state = State.FAULT
    hb.on_tick(0.0)  # a FAULT that ends the run: no more pings
    assert hb.pings == 2 and notifier.sent == 4
    now[0] = 0.3
    app.exit_on_fault = False  # a linked appliance holds the FAULT for a reset: alive
    app.motor.status_age = lambda: 0.5  # whatever the motor says
    hb.on_tick(0.0)
    assert sock.recv(100) == b"WATCHDOG=1"
    assert hb.pings == 3
    hb.stopping("tripped: force limit")
    assert [sock.recv(100) for _ in range(2)] == [b"STATUS=stopped: tripped: force limit",
                                                  b"STOPPING=1"]


# --- can dump --------------------------------------------------------------------------


def test_can_dump_on_sim_decodes_live_traffic() -> None:
    r = _qdd("can", "dump", "--lockstep", "--duration", "1", "--count", "20")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 20
    assert any("cmd     m104 CURRENT" in ln for ln in lines)
    assert any("status  m104 pos" in ln for ln in lines)
    assert "20 frames" in r.stderr
