"""Builders of the link's MAVLink messages, from plain values, each field checked.

HEARTBEAT, COMMAND_ACK, COMMAND_LONG with our request id and expiry, QDD_EVENT and
the saturating QDD_HIGH_LATENCY. :func:`encode_expiry` / :func:`decode_expiry`: a Unix
time carried exactly (to 1/256 s) in two float32 command parameters (the scheme is
documented in ``dialect/qdd.xml``). A value a field cannot hold raises
:class:`~qdd_appliance.errors.FrameError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ..errors import FrameError
from .dialect import qdd as mav2
from .frames import boot_ms

STATUSTEXT_LEN = 50
EVENT_TEXT_LEN = 50

#: The expiry's high part counts this many seconds; the low part is below it.
EXPIRY_SPLIT_S = 65536
#: The low part's step: 8 fractional bits keep it exact in float32.
EXPIRY_STEP_S = 1.0 / 256.0
_FLOAT32_INT_LIMIT = 1 << 24  # integers below this are exact in float32

MAV_STATES = frozenset(range(mav2.MAV_STATE_UNINIT, mav2.MAV_STATE_FLIGHT_TERMINATION + 1))
QDD_STATES = frozenset(range(mav2.QDD_STATE_BOOT, mav2.QDD_STATE_FAULT + 1))
MAV_RESULTS = frozenset(mav2.enums["MAV_RESULT"]) - {mav2.MAV_RESULT_ENUM_END}


def require(ok: bool, what: str) -> None:
    if not ok:
        raise FrameError(what)


def uint(value: int, bits: int, name: str) -> int:
    require(isinstance(value, int) and 0 <= value < 1 << bits,
             f"{name} {value!r} is not a uint{bits}")
    return value


def utf8_prefix(text: str, limit: int) -> bytes:
    """The longest UTF-8 encoding of a prefix of ``text`` that fits ``limit`` bytes."""
    raw = text.encode("utf-8")
    if len(raw) <= limit:
        return raw
    cut = limit
    while cut > 0 and (raw[cut] & 0xC0) == 0x80:  # do not split a character
        cut -= 1
    return raw[:cut]


def heartbeat(state: int, *, armed: bool, system_status: int,
              mav_type: int = mav2.MAV_TYPE_SERVO) -> mav2.MAVLink_heartbeat_message:
    """HEARTBEAT for the appliance in ``state`` (a QDD_STATE value).

    ``custom_mode`` is the state, ``base_mode`` has CUSTOM_MODE_ENABLED and, when
    ``armed`` (the motor may carry current), SAFETY_ARMED; ``system_status`` is a
    MAV_STATE. The autopilot is MAV_AUTOPILOT_INVALID (we are not a flight
    controller); the type defaults to MAV_TYPE_SERVO, MAVLink's type for an
    actuator component.
    """
    require(state in QDD_STATES, f"state {state!r} is not a QDD_STATE")
    require(system_status in MAV_STATES, f"system_status {system_status!r} is not a MAV_STATE")
    base_mode = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base_mode |= mav2.MAV_MODE_FLAG_SAFETY_ARMED
    return mav2.MAVLink_heartbeat_message(
        type=uint(mav_type, 8, "mav_type"), autopilot=mav2.MAV_AUTOPILOT_INVALID,
        base_mode=base_mode, custom_mode=state, system_status=system_status,
        mavlink_version=3)


def command_ack(command: int, result: int, *, target_system: int, target_component: int,
                progress: int = 0, result_param2: int = 0) -> mav2.MAVLink_command_ack_message:
    """COMMAND_ACK: ``result`` is a MAV_RESULT; ``progress`` a percentage when IN_PROGRESS,
    else a QDD_CMD_REASON; ``result_param2`` echoes the command's request id."""
    require(result in MAV_RESULTS, f"result {result!r} is not a MAV_RESULT")
    require(isinstance(result_param2, int) and -(1 << 31) <= result_param2 < 1 << 31,
             f"result_param2 {result_param2!r} is not an int32")
    return mav2.MAVLink_command_ack_message(
        uint(command, 16, "command"), result, uint(progress, 8, "progress"), result_param2,
        uint(target_system, 8, "target_system"), uint(target_component, 8, "target_component"))


def encode_expiry(unix_s: float) -> tuple[float, float]:
    """(param6, param7) carrying the expiry ``unix_s``, rounded down to 1/256 s.

    param6 = floor(E / 65536) and param7 = E - 65536 * param6: both exact in float32.
    """
    require(isinstance(unix_s, int | float) and math.isfinite(unix_s) and unix_s >= 0,
             f"expiry {unix_s!r} is not a finite, non-negative Unix time")
    steps = math.floor(unix_s / EXPIRY_STEP_S)
    per_high = int(EXPIRY_SPLIT_S / EXPIRY_STEP_S)
    high, low_steps = divmod(steps, per_high)
    require(high < _FLOAT32_INT_LIMIT, f"expiry {unix_s!r} is too far in the future")
    return float(high), low_steps * EXPIRY_STEP_S


def decode_expiry(param6: float, param7: float) -> float | None:
    """The expiry (Unix time, s) in a command's params 6 and 7; None if absent or malformed.

    Absent: both 0, or either NaN. Malformed: param6 not a whole number in
    [0, 2^24), or param7 outside [0, 65536). Either way the command must be refused
    (except an emergency stop).
    """
    if math.isnan(param6) or math.isnan(param7) or (param6 == 0 and param7 == 0):
        return None
    if not (math.isfinite(param6) and param6 == math.floor(param6)
            and 0 <= param6 < _FLOAT32_INT_LIMIT):
        return None
    if not (math.isfinite(param7) and 0 <= param7 < EXPIRY_SPLIT_S):
        return None
    return param6 * EXPIRY_SPLIT_S + param7


def decode_request_id(param5: float) -> int:
    """A command's request id (param5): an integer 1..2^24-1, else 0 (none)."""
    if math.isfinite(param5) and param5 == math.floor(param5) and 1 <= param5 < _FLOAT32_INT_LIMIT:
        return int(param5)
    return 0


def command_long(command: int, *, target_system: int, target_component: int,
                 expires_at: float | None, request_id: int = 0,
                 params: Sequence[float] = (), confirmation: int = 0,
                 not_before: float | None = None) -> mav2.MAVLink_command_long_message:
    """COMMAND_LONG for one of our commands: ``params`` are param1..4, then the request id
    (param5) and the expiry (params 6, 7; ``None`` sends none, which only ESTOP accepts);
    ``not_before`` (a time tag, Unix s) goes in params 3 and 4, encoded as the expiry."""
    require(len(params) <= (2 if not_before is not None else 4),
            f"{len(params)} params: our commands take at most 4, 2 with a time tag")
    require(0 <= request_id < _FLOAT32_INT_LIMIT, f"request_id {request_id!r} is not in "
            "0..16777215")
    p = [float(v) for v in params] + [0.0] * (4 - len(params))
    if not_before is not None:
        p[2], p[3] = encode_expiry(not_before)
    p6, p7 = (0.0, 0.0) if expires_at is None else encode_expiry(expires_at)
    return mav2.MAVLink_command_long_message(
        uint(target_system, 8, "target_system"), uint(target_component, 8, "target_component"),
        uint(command, 16, "command"), uint(confirmation, 8, "confirmation"),
        p[0], p[1], p[2], p[3], float(request_id), p6, p7)


def event(t_s: float, seq: int, *, from_state: int, to_state: int, fault_flags: int,
          cause: int, text: str, value: float = math.nan, force: float = math.nan,
          position: float = math.nan) -> mav2.MAVLink_qdd_event_message:
    """QDD_EVENT at ``t_s`` seconds since start; ``text`` cut to 50 bytes of UTF-8."""
    require(from_state in QDD_STATES and to_state in QDD_STATES,
             f"states {from_state!r} -> {to_state!r} are not QDD_STATEs")
    require(cause in mav2.enums["QDD_EVENT_CAUSE"] and cause != mav2.QDD_EVENT_CAUSE_ENUM_END,
             f"cause {cause!r} is not a QDD_EVENT_CAUSE")
    return mav2.MAVLink_qdd_event_message(
        boot_ms(t_s), uint(seq, 32, "seq"), from_state, to_state,
        uint(fault_flags, 32, "fault_flags"), cause, value, force, position,
        utf8_prefix(text, EVENT_TEXT_LEN))


def _sat(value: float, scale: float, lo: int, hi: int, invalid: int) -> int:
    if math.isnan(value):
        return invalid
    scaled = value * scale
    return lo if scaled <= lo else hi if scaled >= hi else round(scaled)


def high_latency(t_s: float, *, state: int, fault_flags: int, force_setpoint: float,
                 force_mean: float, force_max: float, position_mm: float,
                 temperature_c: float, events: int, last_event_seq: int,
                 last_command: int = 0, last_command_id: int = 0,
                 last_command_result: int = mav2.MAV_RESULT_ACCEPTED,
                 ) -> mav2.MAVLink_qdd_high_latency_message:
    """QDD_HIGH_LATENCY from plain values (N, mm, C); every field saturates, NaN is 'unknown'."""
    require(state in QDD_STATES, f"state {state!r} is not a QDD_STATE")
    require(last_command_result in MAV_RESULTS,
             f"last_command_result {last_command_result!r} is not a MAV_RESULT")
    return mav2.MAVLink_qdd_high_latency_message(
        time_boot_ms=boot_ms(t_s), state=state, fault_flags=uint(fault_flags, 32, "fault_flags"),
        force_setpoint=_sat(force_setpoint, 100.0, -32767, 32767, -32768),
        force_mean=_sat(force_mean, 100.0, -32767, 32767, -32768),
        force_max=_sat(force_max, 100.0, -32767, 32767, -32768),
        position=_sat(position_mm, 1000.0, 0, 65534, 65535),
        temperature=_sat(temperature_c, 1.0, -127, 127, -128),
        events=min(max(events, 0), 0xFFFF),
        last_event_seq=uint(last_event_seq, 32, "last_event_seq"),
        last_command=uint(last_command, 16, "last_command"),
        last_command_id=uint(last_command_id, 32, "last_command_id"),
        last_command_result=last_command_result)


__all__ = [
    "EVENT_TEXT_LEN", "EXPIRY_SPLIT_S", "EXPIRY_STEP_S", "STATUSTEXT_LEN", "command_ack",
    "command_long", "decode_expiry", "decode_request_id", "encode_expiry", "event",
    "heartbeat", "high_latency", "require", "uint", "utf8_prefix",
]
