"""The motor's side of the two codec calls of every control tick, bound to one motor and
profile: what the virtual plant's firmware does with the current command, and the status
frame it answers with (:mod:`.bound` is the host's side).

Lockstep runs make these calls every simulated millisecond. :class:`FirmwareCodec` looks
the profile up once and takes a short path for the frames the loop sends and the statuses
the plant reports; anything else (another packet, another motor, a value that is not a
finite number or is out of range) goes to the generic codec, so the result, or the error,
is the generic codec's, byte for byte and value for value (tests hold the two together).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from . import Command, decode_command, encode_reply
from .frame import CanFrame
from .profiles import FirmwareProfile
from .scaling import INT16
from .servo import ServoCommand, ServoPacket, servo_id
from .status import MotorStatus

_I32 = struct.Struct(">i")
_STATUS = struct.Struct(">hhhbB")
_BIG = 1e12  # encode_status's clamp before the int16 one


class FirmwareCodec:
    """``command(frame)`` -> the decoded command (as :func:`~.decode_command`);
    ``reply(status)`` -> the status frame (as :func:`~.encode_reply`)."""

    def __init__(self, profile: FirmwareProfile, motor_id: int) -> None:
        self.profile = profile
        self.motor_id = motor_id
        valid = type(motor_id) is int and 0 <= motor_id <= 255  # else the generic one says so
        self.command: Callable[[CanFrame], Command] = (
            self._current_command() if valid and profile.family == "servo"
            and profile.servo is not None else self._generic_command)
        self.reply: Callable[[MotorStatus], CanFrame] = (
            self._status_reply() if valid and profile.family != "mit-v1"
            else self._generic_reply)

    def _generic_command(self, frame: CanFrame) -> Command:
        return decode_command(self.profile, frame)

    def _generic_reply(self, status: MotorStatus) -> CanFrame:
        return encode_reply(self.profile, status)

    def _current_command(self) -> Callable[[CanFrame], Command]:
        """The current packet to this motor, decoded as decode_servo_command does (the
        value saturated to the profile's range); any other frame, the generic decode."""
        p, s = self.profile, self.profile.servo
        assert s is not None
        arb = servo_id(p, ServoPacket.CURRENT, self.motor_id)
        motor_id = arb & 0xFF  # as decode_servo_command reads it
        scale, lo, hi = s.current_scale, -s.current_max_a, s.current_max_a
        unpack, generic, packet = _I32.unpack, self._generic_command, ServoPacket.CURRENT

        def command(frame: CanFrame) -> Command:
            a, data, ext = frame
            if a != arb or not ext or not 4 <= len(data) <= 8:
                return generic(frame)
            v = unpack(data[:4])[0] / scale
            return ServoCommand(packet, motor_id, lo if v < lo else hi if v > hi else v)

        return command

    def _status_reply(self) -> Callable[[MotorStatus], CanFrame]:
        """encode_status's arithmetic, in the same order, for a status of this motor whose
        values are finite floats and whose error code fits a byte; else the generic one."""
        p = self.profile
        st, motor = p.status, p.motor
        arb, extended = p.ids.reply_id(self.motor_id), p.ids.extended
        k_pos, k_spd, k_cur = (1.0 / st.position_deg_per_lsb, 1.0 / st.speed_erpm_per_lsb,
                               1.0 / st.current_a_per_lsb)
        to_erpm, degrees, isfinite, pack = (motor.output_rad_s_to_erpm, math.degrees,
                                            math.isfinite, _STATUS.pack)
        lo16, hi16, generic, motor_id = INT16[0], INT16[1], self._generic_reply, self.motor_id

        def scaled(v: float, k: float) -> int:
            n = round((-_BIG if v < -_BIG else _BIG if v > _BIG else v) * k)
            return lo16 if n < lo16 else hi16 if n > hi16 else n

        def reply(status: MotorStatus) -> CanFrame:
            mid, pos, vel, cur, temp, err = status
            if (mid != motor_id or type(pos) is not float or type(vel) is not float
                    or type(cur) is not float or type(temp) is not float
                    or type(err) is not int or not 0 <= err <= 255):
                return generic(status)
            deg, erpm = degrees(pos), to_erpm(vel)
            if not isfinite(deg + erpm + cur + temp):  # (a sum is finite if every term is)
                return generic(status)
            t = round(-128.0 if temp < -128 else 127.0 if temp > 127 else temp)
            return CanFrame(arb, pack(scaled(deg, k_pos), scaled(erpm, k_spd),
                                      scaled(cur, k_cur), t, err), extended)

        return reply


__all__ = ["FirmwareCodec"]
