"""Servo-mode codec (extended ids): the seven command packets and the status frame.

Command id = ``command_base | (packet << 8) | motor_id``; payload big-endian.
Every scale and range comes from the firmware profile.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

from ..errors import DecodeError, EncodeError
from .frame import CanFrame
from .profiles import FirmwareProfile, ServoScales
from .scaling import INT16, INT32, clamp, finite, scaled_int
from .status import MotorStatus


class ServoPacket(IntEnum):
    DUTY = 0
    CURRENT = 1
    CURRENT_BRAKE = 2
    RPM = 3
    POSITION = 4
    SET_ORIGIN = 5
    POSITION_VELOCITY = 6


@dataclass(frozen=True, slots=True)
class ServoCommand:
    """A decoded servo-mode command, in engineering units."""

    packet: ServoPacket
    motor_id: int
    value: float  # duty, amps, ERPM, degrees, or origin mode
    speed_erpm: float = 0.0  # position-velocity only
    accel_erpm_s2: float = 0.0  # position-velocity only


def _scales(profile: FirmwareProfile) -> ServoScales:
    if profile.servo is None:
        raise EncodeError(f"profile {profile.name} ({profile.family}) has no servo mode")
    return profile.servo


def _check_id(motor_id: int) -> int:
    if isinstance(motor_id, bool) or not isinstance(motor_id, int) or not 0 <= motor_id <= 255:
        raise EncodeError(f"motor id must be an integer 0-255, got {motor_id!r}")
    return motor_id


def servo_id(profile: FirmwareProfile, packet: ServoPacket, motor_id: int) -> int:
    return profile.ids.command_base | (int(packet) << 8) | _check_id(motor_id)


def _frame(profile: FirmwareProfile, packet: ServoPacket, motor_id: int, data: bytes) -> CanFrame:
    return CanFrame(servo_id(profile, packet, motor_id), data, True)


def _i32(n: int) -> bytes:
    return struct.pack(">i", n)


def make_duty(profile: FirmwareProfile, motor_id: int, duty: float) -> CanFrame:
    s = _scales(profile)
    n = scaled_int("duty", duty, s.duty_scale, -s.duty_max, s.duty_max,
                   int_min=INT32[0], int_max=INT32[1])
    return _frame(profile, ServoPacket.DUTY, motor_id, _i32(n))


def make_current(profile: FirmwareProfile, motor_id: int, amps: float) -> CanFrame:
    s = _scales(profile)
    n = scaled_int("current", amps, s.current_scale, -s.current_max_a, s.current_max_a,
                   int_min=INT32[0], int_max=INT32[1])
    return _frame(profile, ServoPacket.CURRENT, motor_id, _i32(n))


def make_current_brake(profile: FirmwareProfile, motor_id: int, amps: float) -> CanFrame:
    s = _scales(profile)
    n = scaled_int("brake current", amps, s.current_scale, 0.0, s.brake_current_max_a,
                   int_min=0, int_max=INT32[1])
    return _frame(profile, ServoPacket.CURRENT_BRAKE, motor_id, _i32(n))


def make_rpm(profile: FirmwareProfile, motor_id: int, erpm: float) -> CanFrame:
    s = _scales(profile)
    n = scaled_int("speed", erpm, 1.0, -s.erpm_max, s.erpm_max,
                   int_min=INT32[0], int_max=INT32[1])
    return _frame(profile, ServoPacket.RPM, motor_id, _i32(n))


def make_position(profile: FirmwareProfile, motor_id: int, degrees: float) -> CanFrame:
    s = _scales(profile)
    n = scaled_int("position", degrees, s.position_scale, -s.position_max_deg,
                   s.position_max_deg, int_min=INT32[0], int_max=INT32[1])
    return _frame(profile, ServoPacket.POSITION, motor_id, _i32(n))


def make_set_origin(profile: FirmwareProfile, motor_id: int, mode: int = 0) -> CanFrame:
    s = _scales(profile)
    if isinstance(mode, bool) or not isinstance(mode, int) or mode not in s.origin_modes:
        raise EncodeError(f"origin mode must be one of {list(s.origin_modes)}, got {mode!r}")
    return _frame(profile, ServoPacket.SET_ORIGIN, motor_id, bytes([mode]))


def make_position_velocity(
    profile: FirmwareProfile, motor_id: int, degrees: float, erpm: float, accel_erpm_s2: float
) -> CanFrame:
    s = _scales(profile)
    pos = scaled_int("position", degrees, s.position_scale, -s.position_max_deg,
                     s.position_max_deg, int_min=INT32[0], int_max=INT32[1])
    spd = scaled_int("speed", erpm, 1.0 / s.pv_speed_lsb_erpm, -s.erpm_max, s.erpm_max,
                     int_min=INT16[0], int_max=INT16[1])
    acc = scaled_int("acceleration", accel_erpm_s2, 1.0 / s.pv_accel_lsb_erpm_s2,
                     0.0, INT16[1] * s.pv_accel_lsb_erpm_s2, int_min=0, int_max=INT16[1])
    return _frame(profile, ServoPacket.POSITION_VELOCITY, motor_id,
                  struct.pack(">ihh", pos, spd, acc))


_DLC = {
    ServoPacket.DUTY: 4, ServoPacket.CURRENT: 4, ServoPacket.CURRENT_BRAKE: 4,
    ServoPacket.RPM: 4, ServoPacket.POSITION: 4, ServoPacket.SET_ORIGIN: 1,
    ServoPacket.POSITION_VELOCITY: 8,
}


def decode_servo_command(profile: FirmwareProfile, frame: CanFrame) -> ServoCommand:
    """Decode a servo command as the firmware would; refuse anything else."""
    s = _scales(profile)
    if not frame.is_extended:
        raise DecodeError(f"servo commands use extended ids: {frame}")
    if frame.arbitration_id & ~0xFFFF != profile.ids.command_base & ~0xFFFF:
        raise DecodeError(f"not a servo command id: {frame}")
    raw_type = (frame.arbitration_id >> 8) & 0xFF
    try:
        packet = ServoPacket(raw_type)
    except ValueError:
        raise DecodeError(f"unknown servo packet type {raw_type}: {frame}") from None
    motor_id = frame.arbitration_id & 0xFF
    data = frame.data
    if len(data) < _DLC[packet]:
        raise DecodeError(f"{packet.name} needs {_DLC[packet]} bytes, got {len(data)}: {frame}")
    if packet is ServoPacket.SET_ORIGIN:
        if data[0] not in s.origin_modes:
            raise DecodeError(f"unknown origin mode {data[0]}: {frame}")
        return ServoCommand(packet, motor_id, float(data[0]))
    if packet is ServoPacket.POSITION_VELOCITY:
        pos, spd, acc = struct.unpack(">ihh", data[:8])
        return ServoCommand(packet, motor_id,
                            clamp(pos / s.position_scale, -s.position_max_deg, s.position_max_deg),
                            clamp(spd * s.pv_speed_lsb_erpm, -s.erpm_max, s.erpm_max),
                            max(0, acc) * s.pv_accel_lsb_erpm_s2)
    (n,) = struct.unpack(">i", data[:4])
    # The firmware saturates out-of-range values: so does its emulation.
    if packet is ServoPacket.DUTY:
        value = clamp(n / s.duty_scale, -s.duty_max, s.duty_max)
    elif packet is ServoPacket.CURRENT:
        value = clamp(n / s.current_scale, -s.current_max_a, s.current_max_a)
    elif packet is ServoPacket.CURRENT_BRAKE:
        value = clamp(n / s.current_scale, 0.0, s.brake_current_max_a)
    elif packet is ServoPacket.RPM:
        value = clamp(float(n), -s.erpm_max, s.erpm_max)
    else:
        value = clamp(n / s.position_scale, -s.position_max_deg, s.position_max_deg)
    return ServoCommand(packet, motor_id, value)


# --- status frame -------------------------------------------------------------------------


def status_id(profile: FirmwareProfile, motor_id: int) -> int:
    return profile.ids.reply_id(_check_id(motor_id))


def encode_status(profile: FirmwareProfile, status: MotorStatus) -> CanFrame:
    """The 8-byte servo-format status frame (the plant's side)."""
    st = profile.status
    deg = math.degrees(finite("position", status.position_rad))
    erpm = profile.motor.output_rad_s_to_erpm(finite("velocity", status.velocity_rad_s))
    big = 1e12
    pos = scaled_int("position", deg, 1.0 / st.position_deg_per_lsb, -big, big,
                     int_min=INT16[0], int_max=INT16[1])
    spd = scaled_int("speed", erpm, 1.0 / st.speed_erpm_per_lsb, -big, big,
                     int_min=INT16[0], int_max=INT16[1])
    cur = scaled_int("current", status.current_a, 1.0 / st.current_a_per_lsb, -big, big,
                     int_min=INT16[0], int_max=INT16[1])
    temp = scaled_int("temperature", status.temperature_c, 1.0, -128, 127,
                      int_min=-128, int_max=127)
    err = status.error_code
    if not 0 <= err <= 255:
        raise EncodeError(f"error code must be 0-255, got {err}")
    data = struct.pack(">hhhbB", pos, spd, cur, temp, err)
    return CanFrame(status_id(profile, status.motor_id), data, profile.ids.extended)


def decode_status(profile: FirmwareProfile, frame: CanFrame) -> MotorStatus:
    """Decode a servo-format status frame (servo mode and MIT V3 feedback)."""
    if frame.is_extended != profile.ids.extended:
        raise DecodeError(f"status frames use {'extended' if profile.ids.extended else 'standard'}"
                          f" ids: {frame}")
    if profile.ids.reply_adds_motor_id:
        if frame.arbitration_id & ~0xFF != profile.ids.reply_base:
            raise DecodeError(f"not a status id: {frame}")
    elif frame.arbitration_id != profile.ids.reply_base:
        raise DecodeError(f"not a status id: {frame}")
    if len(frame.data) < 8:
        raise DecodeError(f"status frame needs 8 bytes, got {len(frame.data)}: {frame}")
    pos, spd, cur, temp, err = struct.unpack(">hhhbB", frame.data[:8])
    st = profile.status
    return MotorStatus(
        motor_id=frame.arbitration_id & 0xFF,
        position_rad=math.radians(pos * st.position_deg_per_lsb),
        velocity_rad_s=profile.motor.erpm_to_output_rad_s(spd * st.speed_erpm_per_lsb),
        current_a=cur * st.current_a_per_lsb,
        temperature_c=float(temp),
        error_code=err,
    )
