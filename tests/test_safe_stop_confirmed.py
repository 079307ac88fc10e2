"""``qdd safe-stop`` confirmed by the motor (issue 15): zero frames sent are not a motor
stopped. Confirmed only by a status at zero current after the frames; an empty bus,
or a motor whose current stays up, is "not confirmed" (exit 7), and systemd's
ExecStopPost does not fail the unit for it."""

from __future__ import annotations

import subprocess
import sys
import threading
import uuid
from pathlib import Path

from qdd_appliance.app.exitcodes import EXIT_NOT_CONFIRMED
from qdd_appliance.hardware.bus import BusConfig, open_bus, recv_frame, send_frame
from qdd_appliance.hardware.safestop import safe_stop_confirmed
from qdd_appliance.plant.sim import RealtimePlantThread, VirtualPlant
from qdd_appliance.protocol import MotorStatus, encode_reply
from qdd_appliance.protocol.profiles import load_profile

ROOT = Path(__file__).resolve().parent.parent
PROF = load_profile("ak60-6-servo")


def _channel() -> str:
    return f"safestop-{uuid.uuid4().hex}"


def test_an_empty_bus_is_not_confirmed_and_exits_7() -> None:
    cfg = BusConfig("virtual", _channel())
    res = safe_stop_confirmed(cfg, PROF, 104, confirm_s=0.2)
    assert res.sent == 3 and not res.confirmed and res.status is None
    assert "no status from motor 104" in res.why
    r = subprocess.run([sys.executable, "-m", "qdd_appliance", "safe-stop", "--config",
                        "configs/pi.toml", "--set", "bus.interface=virtual", "--set",
                        f"bus.channel={_channel()}", "--confirm", "0.2"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == EXIT_NOT_CONFIRMED == 7, r.stderr
    assert "3/3 zero-current frames sent" in r.stdout
    assert "zero current not confirmed: no status from motor 104" in r.stderr


def test_a_motor_answering_at_zero_current_confirms() -> None:
    channel = _channel()
    bus = open_bus(BusConfig("virtual", channel))
    plant = VirtualPlant(bus, PROF, motor_id=104, seed=1)
    plant.state.current_a = -0.73  # what the last frame before a SIGKILL left
    try:
        with RealtimePlantThread(plant):
            res = safe_stop_confirmed(BusConfig("virtual", channel), PROF, 104)
    finally:
        bus.shutdown()
    assert res.confirmed, res.why
    assert res.status is not None and abs(res.status.current_a) <= 0.25


def test_a_current_that_stays_up_is_not_confirmed() -> None:
    """A motor (a stuck driver board) that answers every command with 2 A."""
    channel = _channel()
    bus = open_bus(BusConfig("virtual", channel))
    stop = threading.Event()
    stuck = encode_reply(PROF, MotorStatus(104, 0.1, 0.0, 2.0, 30.0, 0))

    def answer() -> None:
        while not stop.is_set():
            if recv_frame(bus, 0.01) is not None:
                send_frame(bus, stuck)

    t = threading.Thread(target=answer, daemon=True)
    t.start()
    try:
        res = safe_stop_confirmed(BusConfig("virtual", channel), PROF, 104, confirm_s=0.2)
    finally:
        stop.set()
        t.join(5.0)
        bus.shutdown()
    assert not res.confirmed and res.status is not None
    assert "still reports +2.00 A" in res.why


def test_exec_stop_post_does_not_fail_the_unit_when_not_confirmed() -> None:
    unit = (ROOT / "systemd" / "qdd-appliance.service").read_text().splitlines()
    (line,) = [ln for ln in unit if ln.startswith("ExecStopPost=")]
    assert line.startswith("ExecStopPost=-/")  # "-": its exit status is logged, not fatal
    assert "qdd safe-stop" in line
