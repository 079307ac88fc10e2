"""MIT-mode codec: V1.x/V2 firmware (standard ids) and V3 firmware (extended ids).

V1/V2: command on id ``command_base | motor_id`` (11 bit), order P V Kp Kd T;
special frames FF x7 FC/FD/FE enter, exit, set zero; reply D0 driver id, then
P(16) V(12) effort(12), temperature, error.
V3: command on ``(8 << 8) | motor_id`` (29 bit), order Kp Kd P V T; feedback is
the servo-format status frame (see :mod:`.servo`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from ..errors import DecodeError, EncodeError
from .frame import CanFrame
from .profiles import FirmwareProfile, MitRanges
from .scaling import finite, float_to_uint, uint_to_float
from .status import MotorStatus


@dataclass(frozen=True, slots=True)
class MitCommand:
    position_rad: float
    velocity_rad_s: float
    kp: float
    kd: float
    torque_nm: float


class MitSpecial(Enum):
    ENTER = 0xFC  # enter motor mode (also a state query)
    EXIT = 0xFD
    SET_ZERO = 0xFE  # the motor does not answer for about 0.5-1.5 s afterwards


def _ranges(profile: FirmwareProfile) -> MitRanges:
    if profile.mit is None:
        raise EncodeError(f"profile {profile.name} ({profile.family}) has no MIT mode")
    return profile.mit


def _check_id(motor_id: int, extended: bool) -> int:
    # Motor ids are one byte on every family: the V1/V2 reply carries the id in D0, and
    # decode_mit_command only accepts ``command_base | 0..255``.
    top = 0xFF
    if isinstance(motor_id, bool) or not isinstance(motor_id, int) or not 0 <= motor_id <= top:
        raise EncodeError(f"motor id must be an integer 0-{top}, got {motor_id!r}")
    return motor_id


def command_id(profile: FirmwareProfile, motor_id: int) -> int:
    return profile.ids.command_base | _check_id(motor_id, profile.ids.extended)


def _pack_fields(m: MitRanges, cmd: MitCommand) -> tuple[int, int, int, int, int]:
    p = float_to_uint(finite("position", cmd.position_rad), m.p_min, m.p_max, m.p_bits)
    v = float_to_uint(finite("velocity", cmd.velocity_rad_s), m.v_min, m.v_max, m.v_bits)
    kp = float_to_uint(finite("kp", cmd.kp), m.kp_min, m.kp_max, m.kp_bits)
    kd = float_to_uint(finite("kd", cmd.kd), m.kd_min, m.kd_max, m.kd_bits)
    t = float_to_uint(finite("torque", cmd.torque_nm), m.t_min, m.t_max, m.t_bits)
    return p, v, kp, kd, t


def make_mit(profile: FirmwareProfile, motor_id: int, cmd: MitCommand) -> CanFrame:
    m = _ranges(profile)
    p, v, kp, kd, t = _pack_fields(m, cmd)
    if profile.family == "mit-v3":
        data = bytes([
            kp >> 4, ((kp & 0xF) << 4) | (kd >> 8), kd & 0xFF,
            p >> 8, p & 0xFF,
            v >> 4, ((v & 0xF) << 4) | (t >> 8), t & 0xFF,
        ])
    else:
        if (p, v, kp, kd) == (0xFFFF, 0xFFF, 0xFFF, 0xFFF) and t in (0xFFC, 0xFFD, 0xFFE):
            # FF x7 FC/FD/FE is a special frame (enter / exit / SET ZERO): a command must
            # never alias one. Kd one code lower (one quantum) changes D6 away from FF.
            kd = 0xFFE
        data = bytes([
            p >> 8, p & 0xFF,
            v >> 4, ((v & 0xF) << 4) | (kp >> 8), kp & 0xFF,
            kd >> 4, ((kd & 0xF) << 4) | (t >> 8), t & 0xFF,
        ])
    return CanFrame(command_id(profile, motor_id), data, profile.ids.extended)


def make_special(profile: FirmwareProfile, motor_id: int, which: MitSpecial) -> CanFrame:
    if profile.family != "mit-v1":
        raise EncodeError(f"{which.name} frames exist only on MIT V1/V2 firmware, "
                          f"not {profile.family}")
    return CanFrame(command_id(profile, motor_id), b"\xff" * 7 + bytes([which.value]), False)


def decode_mit_command(profile: FirmwareProfile, frame: CanFrame) -> MitCommand | MitSpecial:
    """Decode an MIT command frame as the firmware would."""
    m = _ranges(profile)
    if frame.is_extended != profile.ids.extended:
        raise DecodeError(f"{profile.family} commands use "
                          f"{'extended' if profile.ids.extended else 'standard'} ids: {frame}")
    if frame.arbitration_id & ~0xFF != profile.ids.command_base:
        raise DecodeError(f"not an MIT command id: {frame}")
    d = frame.data
    if len(d) != 8:
        raise DecodeError(f"MIT command needs 8 bytes, got {len(d)}: {frame}")
    if profile.family == "mit-v1" and d[:7] == b"\xff" * 7 and d[7] in (0xFC, 0xFD, 0xFE):
        return MitSpecial(d[7])
    if profile.family == "mit-v3":
        kp = (d[0] << 4) | (d[1] >> 4)
        kd = ((d[1] & 0xF) << 8) | d[2]
        p = (d[3] << 8) | d[4]
        v = (d[5] << 4) | (d[6] >> 4)
        t = ((d[6] & 0xF) << 8) | d[7]
    else:
        p = (d[0] << 8) | d[1]
        v = (d[2] << 4) | (d[3] >> 4)
        kp = ((d[3] & 0xF) << 8) | d[4]
        kd = (d[5] << 4) | (d[6] >> 4)
        t = ((d[6] & 0xF) << 8) | d[7]
    return MitCommand(
        position_rad=uint_to_float(p, m.p_min, m.p_max, m.p_bits),
        velocity_rad_s=uint_to_float(v, m.v_min, m.v_max, m.v_bits),
        kp=uint_to_float(kp, m.kp_min, m.kp_max, m.kp_bits),
        kd=uint_to_float(kd, m.kd_min, m.kd_max, m.kd_bits),
        torque_nm=uint_to_float(t, m.t_min, m.t_max, m.t_bits),
    )


# --- V1/V2 reply ----------------------------------------------------------------------------

def _temp_to_byte(m: MitRanges, celsius: float) -> int:
    if m.temperature == "minus40":
        raw = celsius + 40.0
    elif m.temperature == "scaled100":
        raw = celsius * 255.0 / 100.0
    else:
        raw = celsius
    return max(0, min(255, round(raw)))


def _byte_to_temp(m: MitRanges, raw: int) -> float:
    if m.temperature == "minus40":
        return raw - 40.0
    if m.temperature == "scaled100":
        return raw * 100.0 / 255.0
    return float(raw)


def _effort_to_current(profile: FirmwareProfile, effort: float) -> float:
    m = _ranges(profile)
    if m.reply_effort == "current":
        return effort
    return effort / profile.motor.output_torque_per_amp


def encode_mit_reply(profile: FirmwareProfile, status: MotorStatus) -> CanFrame:
    """The V1/V2 reply frame (the plant's side)."""
    m = _ranges(profile)
    if profile.family != "mit-v1":
        raise EncodeError("MIT V3 feedback is the servo status frame")
    p = float_to_uint(finite("position", status.position_rad), m.p_min, m.p_max, m.p_bits)
    v = float_to_uint(finite("velocity", status.velocity_rad_s), m.v_min, m.v_max, m.v_bits)
    amps = finite("current", status.current_a)
    effort = amps if m.reply_effort == "current" else amps * profile.motor.output_torque_per_amp
    i = float_to_uint(effort, m.reply_effort_min, m.reply_effort_max, 12)
    data = bytes([
        _check_id(status.motor_id, False) & 0xFF, p >> 8, p & 0xFF, v >> 4,
        ((v & 0xF) << 4) | (i >> 8), i & 0xFF,
        _temp_to_byte(m, finite("temperature", status.temperature_c)),
        max(0, min(255, status.error_code)),
    ])
    return CanFrame(profile.ids.reply_id(status.motor_id), data, False)


def decode_mit_reply(profile: FirmwareProfile, frame: CanFrame) -> MotorStatus:
    m = _ranges(profile)
    if profile.family != "mit-v1":
        raise DecodeError("MIT V3 feedback is the servo status frame")
    if frame.is_extended or frame.arbitration_id & ~0xFF != profile.ids.reply_base & ~0xFF:
        raise DecodeError(f"not an MIT reply id: {frame}")
    d = frame.data
    if len(d) < 6:
        raise DecodeError(f"MIT reply needs 6 or 8 bytes, got {len(d)}: {frame}")
    p = (d[1] << 8) | d[2]
    v = (d[3] << 4) | (d[4] >> 4)
    i = ((d[4] & 0xF) << 8) | d[5]
    effort = uint_to_float(i, m.reply_effort_min, m.reply_effort_max, 12)
    return MotorStatus(
        motor_id=d[0],
        position_rad=uint_to_float(p, m.p_min, m.p_max, m.p_bits),
        velocity_rad_s=uint_to_float(v, m.v_min, m.v_max, m.v_bits),
        current_a=_effort_to_current(profile, effort),
        temperature_c=_byte_to_temp(m, d[6]) if len(d) >= 7 else float("nan"),
        error_code=d[7] if len(d) >= 8 else 0,
    )
