"""Pure encode/decode of CubeMars AK CAN frames, parameterised by a firmware profile.

:func:`decode_command` is what a motor does with a frame; :func:`decode_reply` is what
a host does with one. Both return a value or raise :class:`~qdd_appliance.errors.ProtocolError`.
"""

from __future__ import annotations

import math
import sys

from ..errors import DecodeError
from .frame import CanFrame
from .mit import (
    MitCommand,
    MitSpecial,
    decode_mit_command,
    decode_mit_reply,
    encode_mit_reply,
    make_mit,
    make_special,
)
from .profiles import FirmwareProfile
from .scaling import finite
from .servo import (
    ServoCommand,
    ServoPacket,
    decode_servo_command,
    decode_status,
    encode_status,
    make_current,
    make_current_brake,
    make_duty,
    make_position,
    make_position_velocity,
    make_rpm,
    make_set_origin,
)
from .status import MotorStatus

Command = ServoCommand | MitCommand | MitSpecial

__all__ = [
    "CanFrame",
    "Command",
    "MitCommand",
    "MitSpecial",
    "MotorStatus",
    "ServoCommand",
    "ServoPacket",
    "decode_command",
    "decode_mit_command",
    "decode_mit_reply",
    "decode_reply",
    "decode_servo_command",
    "decode_status",
    "encode_mit_reply",
    "encode_reply",
    "encode_status",
    "make_current",
    "make_current_brake",
    "make_current_command",
    "make_duty",
    "make_mit",
    "make_position",
    "make_position_velocity",
    "make_rpm",
    "make_set_origin",
    "make_special",
    "make_zero_current",
]


def _frame_ok(frame: CanFrame) -> None:
    if len(frame.data) > 8:
        raise DecodeError(f"CAN 2.0 payloads hold at most 8 bytes, got {len(frame.data)}")
    top = 0x1FFFFFFF if frame.is_extended else 0x7FF
    if not 0 <= frame.arbitration_id <= top:
        raise DecodeError(f"arbitration id {frame.arbitration_id:#x} out of range")


def decode_command(profile: FirmwareProfile, frame: CanFrame) -> Command:
    """Decode a host-to-motor frame the way the motor's firmware does."""
    _frame_ok(frame)
    if profile.family == "servo":
        return decode_servo_command(profile, frame)
    return decode_mit_command(profile, frame)


def decode_reply(profile: FirmwareProfile, frame: CanFrame) -> MotorStatus:
    """Decode a motor-to-host status frame."""
    _frame_ok(frame)
    if profile.family == "mit-v1":
        return decode_mit_reply(profile, frame)
    return decode_status(profile, frame)


def encode_reply(profile: FirmwareProfile, status: MotorStatus) -> CanFrame:
    """The status frame this profile's firmware sends."""
    if profile.family == "mit-v1":
        return encode_mit_reply(profile, status)
    return encode_status(profile, status)


def make_zero_current(profile: FirmwareProfile, motor_id: int) -> CanFrame:
    """The safe command: zero current (servo) or zero torque, zero gains (MIT)."""
    if profile.family == "servo":
        return make_current(profile, motor_id, 0.0)
    return make_mit(profile, motor_id, MitCommand(0.0, 0.0, 0.0, 0.0, 0.0))


def make_current_command(profile: FirmwareProfile, motor_id: int, amps: float) -> CanFrame:
    """A pure current (torque) command in whichever mode the profile speaks."""
    if profile.family == "servo":
        return make_current(profile, motor_id, amps)
    torque = finite("current", amps) * profile.motor.output_torque_per_amp
    if math.isinf(torque):  # finite amps near the float maximum: saturate, do not refuse
        torque = math.copysign(sys.float_info.max, torque)
    return make_mit(profile, motor_id, MitCommand(0.0, 0.0, 0.0, 0.0, torque))
