"""The two codec calls of every control tick, bound to one motor and profile.

The generic codec (:mod:`.servo`, :mod:`.mit`) looks up the profile's scales, ranges and
ids on every call and checks them again; the control loop makes the same two calls
every tick for one motor. :class:`BoundCodec` does those lookups once, at construction,
and keeps the checks that depend on the frame or the value. It is the generic codec's
result byte for byte and value for value (tests hold the two to each other), for the
servo family; the MIT family keeps the generic calls (it is not the loop's default).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from ..errors import DecodeError, EncodeError
from . import decode_reply, make_current_command
from .frame import CanFrame
from .profiles import FirmwareProfile
from .scaling import INT32
from .servo import ServoPacket, servo_id
from .status import MotorStatus

_I32 = struct.Struct(">i")
_STATUS = struct.Struct(">hhhbB")


class BoundCodec:
    """``current(amps)`` -> the current command frame; ``status(frame)`` -> the status.
    Both raise as the generic codec does (EncodeError, DecodeError)."""

    def __init__(self, profile: FirmwareProfile, motor_id: int) -> None:
        self.profile = profile
        self.motor_id = motor_id
        self.current: Callable[[float], CanFrame]
        self.status: Callable[[CanFrame], MotorStatus]
        if profile.family == "servo" and profile.servo is not None:
            self.current = self._servo_current()
        else:
            self.current = self._generic_current
        if profile.family != "mit-v1":
            self.status = self._servo_status()
        else:
            self.status = self._generic_status

    def _generic_current(self, amps: float) -> CanFrame:
        return make_current_command(self.profile, self.motor_id, amps)

    def _generic_status(self, frame: CanFrame) -> MotorStatus:
        return decode_reply(self.profile, frame)

    def _servo_current(self) -> Callable[[float], CanFrame]:
        s = self.profile.servo
        assert s is not None
        arb = servo_id(self.profile, ServoPacket.CURRENT, self.motor_id)
        scale, lo, hi = s.current_scale, -s.current_max_a, s.current_max_a
        imin, imax = INT32
        pack, isfinite, new = _I32.pack, math.isfinite, tuple.__new__

        def current(amps: float) -> CanFrame:
            if (isinstance(amps, bool) or not isinstance(amps, int | float)
                    or not isfinite(amps)):
                raise EncodeError(f"current must be a finite number, got {amps!r}")
            v = lo if amps < lo else hi if amps > hi else amps
            n = round(v * scale)
            n = imin if n < imin else imax if n > imax else n
            return new(CanFrame, (arb, pack(n), True))  # (the named tuple's constructor: 2x)

        return current

    def _servo_status(self) -> Callable[[CanFrame], MotorStatus]:
        p = self.profile
        ids, st = p.ids, p.status
        extended, base, adds = ids.extended, ids.reply_base, ids.reply_adds_motor_id
        kind = "extended" if extended else "standard"
        deg_k, spd_k, cur_k = st.position_deg_per_lsb, st.speed_erpm_per_lsb, st.current_a_per_lsb
        # erpm_to_output_rad_s inlined: erpm * 2 pi / (60 pole pairs gear), the same
        # operations in the same order (its divisor computed once, as it computes it)
        two_pi_divisor = 60.0 * p.motor.pole_pairs * p.motor.gear_ratio
        radians, unpack, new = math.radians, _STATUS.unpack, tuple.__new__

        def status(frame: CanFrame) -> MotorStatus:
            arb, data, ext = frame
            if len(data) > 8:
                raise DecodeError(f"CAN 2.0 payloads hold at most 8 bytes, got {len(data)}")
            if not 0 <= arb <= (0x1FFFFFFF if ext else 0x7FF):
                raise DecodeError(f"arbitration id {arb:#x} out of range")
            if ext != extended:
                raise DecodeError(f"status frames use {kind} ids: {frame}")
            if (arb & ~0xFF if adds else arb) != base:
                raise DecodeError(f"not a status id: {frame}")
            if len(data) < 8:
                raise DecodeError(f"status frame needs 8 bytes, got {len(data)}: {frame}")
            pos, spd, cur, temp, err = unpack(data)
            # (the tuple built directly: half the cost of the named tuple's constructor)
            return new(MotorStatus, (arb & 0xFF, radians(pos * deg_k),
                                     spd * spd_k * 2.0 * 3.141592653589793 / two_pi_divisor,
                                     cur * cur_k, float(temp), err))

        return status


__all__ = ["BoundCodec"]
