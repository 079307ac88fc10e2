"""AK frames decoded for people: each frame as a command, a status, or raw bytes.

:func:`describe` is pure: a frame and the firmware profile in, one line out.
:class:`DumpPrinter` is a python-can listener that prints each frame it is given
(live from a bus, or from a log file read with ``can.LogReader``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import can

from .. import protocol
from ..errors import BusError, DecodeError
from ..protocol import CanFrame, MitCommand, MitSpecial, MotorStatus, ServoCommand, ServoPacket
from ..protocol.profiles import FirmwareProfile
from .bus import from_message

_UNITS = {
    ServoPacket.DUTY: "duty", ServoPacket.CURRENT: "A", ServoPacket.CURRENT_BRAKE: "A (brake)",
    ServoPacket.RPM: "ERPM", ServoPacket.POSITION: "deg", ServoPacket.SET_ORIGIN: "(mode)",
}


def is_reply_id(profile: FirmwareProfile, frame: CanFrame) -> bool:
    """The frame sits on a status id of this profile (any motor id)."""
    ids = profile.ids
    if frame.is_extended != ids.extended:
        return False
    if ids.reply_adds_motor_id:
        return frame.arbitration_id & ~0xFF == ids.reply_base
    return frame.arbitration_id == ids.reply_base


def describe(profile: FirmwareProfile, frame: CanFrame) -> str:
    """``status m104 ...``, ``cmd m104 CURRENT ...``, or ``raw`` when it does not decode."""
    if is_reply_id(profile, frame):
        try:
            return describe_status(protocol.decode_reply(profile, frame), profile)
        except DecodeError as exc:
            return f"raw     (status id, does not decode: {exc.message})"
    try:
        return describe_command(protocol.decode_command(profile, frame))
    except DecodeError:
        return "raw"


def describe_status(s: MotorStatus, profile: FirmwareProfile) -> str:
    err = f"{s.error_code} ({profile.error_name(s.error_code)})" if s.error_code else "0"
    deg = math.degrees(s.position_rad)
    return (f"status  m{s.motor_id:<3} pos {s.position_rad:+9.4f} rad ({deg:+8.2f} deg)"
            f"  vel {s.velocity_rad_s:+8.3f} rad/s  I {s.current_a:+7.3f} A"
            f"  T {s.temperature_c:5.1f} C  err {err}")


def describe_command(cmd: protocol.Command) -> str:
    if isinstance(cmd, ServoCommand):
        if cmd.packet is ServoPacket.POSITION_VELOCITY:
            return (f"cmd     m{cmd.motor_id:<3} POSITION_VELOCITY {cmd.value:+.4f} deg "
                    f"at {cmd.speed_erpm:.0f} ERPM, {cmd.accel_erpm_s2:.0f} ERPM/s^2")
        return f"cmd     m{cmd.motor_id:<3} {cmd.packet.name} {cmd.value:+.4f} {_UNITS[cmd.packet]}"
    if isinstance(cmd, MitSpecial):
        return f"cmd     MIT {cmd.name}"
    assert isinstance(cmd, MitCommand)
    return (f"cmd     MIT p {cmd.position_rad:+.4f} rad  v {cmd.velocity_rad_s:+.3f} rad/s  "
            f"kp {cmd.kp:.2f}  kd {cmd.kd:.3f}  T {cmd.torque_nm:+.4f} Nm")


def format_message(profile: FirmwareProfile, msg: can.Message, t0: float) -> str:
    """One printed line: time since ``t0``, the frame, and what it says."""
    if msg.is_error_frame:
        return f"{msg.timestamp - t0:11.6f}  error frame"
    frame = from_message(msg)
    return f"{msg.timestamp - t0:11.6f}  {frame!s:<34}  {describe(profile, frame)}"


class DumpPrinter(can.Listener):
    """Prints each message it receives; calls ``on_limit`` once ``limit`` frames are out."""

    def __init__(self, profile: FirmwareProfile, write: Callable[[str], None], *,
                 limit: int | None = None, on_limit: Callable[[], None] = lambda: None) -> None:
        self.profile = profile
        self.count = 0
        self._write = write
        self._limit = limit
        self._on_limit = on_limit
        self._t0: float | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if self._limit is not None and self.count >= self._limit:
            return
        if self._t0 is None:
            self._t0 = float(msg.timestamp)
        try:
            self._write(format_message(self.profile, msg, self._t0))
        except BrokenPipeError:  # `qdd can dump | head`: the reader left
            self._limit = self.count
            self._on_limit()
            return
        self.count += 1
        if self._limit is not None and self.count >= self._limit:
            self._on_limit()

    def stop(self) -> None:
        """Nothing to close."""


def dump_bus(bus: can.BusABC, listener: can.Listener, stop: threading.Event,
             duration_s: float | None) -> None:
    """Feed frames from ``bus`` to ``listener`` until ``stop`` or ``duration_s``."""
    deadline = math.inf if duration_s is None else time.monotonic() + duration_s
    while not stop.is_set() and (left := deadline - time.monotonic()) > 0:
        try:
            msg = bus.recv(timeout=min(0.1, left))
        except (can.CanError, OSError, ValueError) as exc:
            raise BusError(f"receive failed: {exc}") from exc
        if msg is not None:
            listener.on_message_received(msg)


__all__ = [
    "DumpPrinter",
    "describe",
    "describe_command",
    "describe_status",
    "dump_bus",
    "format_message",
    "is_reply_id",
]
