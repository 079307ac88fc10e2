"""Decoding frames for `qdd can dump`: commands, status, raw; from a live bus or a log."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from click.testing import CliRunner

from qdd_appliance import protocol
from qdd_appliance.app.exitcodes import EXIT_CONFIG
from qdd_appliance.cli.main import main
from qdd_appliance.hardware.bus import to_message
from qdd_appliance.hardware.candump import DumpPrinter, describe
from qdd_appliance.protocol import CanFrame, MitCommand, MotorStatus
from qdd_appliance.protocol.profiles import load_profile

SERVO = load_profile("ak60-6-servo")
MIT = load_profile("ak60-6-mit-v1")


def test_servo_current_command() -> None:
    frame = protocol.make_current(SERVO, 104, 1.5)
    assert describe(SERVO, frame) == "cmd     m104 CURRENT +1.5000 A"
    assert describe(SERVO, protocol.make_zero_current(SERVO, 104)).endswith("CURRENT +0.0000 A")


def test_servo_status() -> None:
    st = MotorStatus(104, 0.5, -2.0, 1.25, 31.0, 0)
    text = describe(SERVO, protocol.encode_reply(SERVO, st))
    assert text.startswith("status  m104 pos")
    assert "I  +1.250 A" in text and "T  31.0 C" in text and text.endswith("err 0")
    faulted = describe(SERVO, protocol.encode_reply(SERVO, MotorStatus(104, 0, 0, 0, 90, 1)))
    assert faulted.endswith("err 1 (over-temperature)")


def test_position_velocity_and_set_origin() -> None:
    pv = describe(SERVO, protocol.make_position_velocity(SERVO, 7, 90.0, 1000.0, 500.0))
    assert pv == "cmd     m7   POSITION_VELOCITY +90.0000 deg at 1000 ERPM, 500 ERPM/s^2"
    assert "SET_ORIGIN" in describe(SERVO, protocol.make_set_origin(SERVO, 7, 1))


def test_undecodable_frames_are_raw() -> None:
    assert describe(SERVO, CanFrame(0x7FF, b"\x01\x02", False)) == "raw"
    assert describe(SERVO, CanFrame(0x0968, b"", True)) == "raw"  # packet 9 does not exist
    short = describe(SERVO, CanFrame(0x2968, b"\x00\x01", True))
    assert short.startswith("raw     (status id, does not decode")


def test_mit_frames() -> None:
    cmd = protocol.make_mit(MIT, 1, MitCommand(0.0, 0.0, 0.0, 0.0, 1.0))
    text = describe(MIT, cmd)
    assert text.startswith("cmd     MIT p ") and text.endswith("T +1.0000 Nm")
    st = protocol.encode_reply(MIT, MotorStatus(1, 0.1, 0.0, 0.5, 30.0, 0))
    assert describe(MIT, st).startswith("status  m1")
    special = protocol.make_special(MIT, 1, protocol.MitSpecial.ENTER)
    assert describe(MIT, special) == "cmd     MIT ENTER"


def test_printer_stops_at_the_limit() -> None:
    out: list[str] = []
    hits: list[bool] = []
    printer = DumpPrinter(SERVO, out.append, limit=2, on_limit=lambda: hits.append(True))
    for amps in (0.0, 1.0, 2.0):
        msg = to_message(protocol.make_current(SERVO, 104, amps))
        msg.timestamp = 100.0 + amps
        printer.on_message_received(msg)
    assert printer.count == 2 and hits == [True]
    assert out[0].startswith("   0.000000  00000168 [4] 00 00 00 00")
    assert out[1].startswith("   1.000000  00000168 [4] 00 00 03 E8")


def test_can_dump_decodes_a_log_file(tmp_path: Path) -> None:
    log = tmp_path / "x.asc"
    writer = can.Logger(str(log))
    frames = [protocol.make_current(SERVO, 104, 0.5),
              protocol.encode_reply(SERVO, MotorStatus(104, 0.2, 0.0, 0.5, 25.0, 0)),
              CanFrame(0x123, b"\xde\xad", False)]
    for i, f in enumerate(frames):
        msg = to_message(f)
        msg.timestamp = 1.0 + i
        writer.on_message_received(msg)
    writer.stop()
    result = CliRunner().invoke(main, ["can", "dump", "--file", str(log)], env={})
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert len(lines) == 3
    assert "cmd     m104 CURRENT +0.5000 A" in lines[0]
    assert "status  m104" in lines[1]
    assert lines[2].rstrip().endswith("raw")


@pytest.mark.parametrize(("name", "content", "says"), [
    ("garbage.blf", bytes(range(256)) * 2, "not a readable CAN log"),
    ("short.blf", b"LOGG", "not a readable CAN log"),
    ("empty.asc", b"", "no CAN frames"),
    ("text.asc", b"hello\nnot a log\n", "no CAN frames"),
])
def test_can_dump_refuses_a_file_that_is_not_a_can_log(tmp_path: Path, name: str,
                                                      content: bytes, says: str) -> None:
    log = tmp_path / name
    log.write_bytes(content)
    result = CliRunner().invoke(main, ["can", "dump", "--file", str(log)], env={})
    assert result.exit_code == EXIT_CONFIG, result.output  # a usage error, not FAULT (1)
    assert says in result.stderr and "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
