"""What an operator asks an appliance and what comes back: the commands by their CLI
names and their parameters, a command's and a parameter's outcome. Pure: no zenoh."""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass

from ...errors import LinkError
from ..dialect import qdd as mav2

PARAM_ID_LEN = 16

#: The commands by their CLI names.
COMMANDS: dict[str, int] = {
    "arm": mav2.MAV_CMD_QDD_ARM,
    "disarm": mav2.MAV_CMD_QDD_DISARM,
    "set-force": mav2.MAV_CMD_QDD_SET_FORCE,
    "release": mav2.MAV_CMD_QDD_RELEASE,
    "retract": mav2.MAV_CMD_QDD_RETRACT,
    "estop": mav2.MAV_CMD_QDD_ESTOP,
    "reset": mav2.MAV_CMD_QDD_RESET_FAULT,
    "set-zero": mav2.MAV_CMD_QDD_SET_ZERO,
    "stop-profile": mav2.MAV_CMD_QDD_STOP_PROFILE,
}
#: ``qdd cmd D profile FILE``: an upload, then MAV_CMD_QDD_PLAY_PROFILE (Operator.send_profile)
PROFILE_ACTION = "profile"
ZERO_TARGETS = {"position": mav2.QDD_ZERO_TARGET_POSITION,
                "force": mav2.QDD_ZERO_TARGET_FORCE}

#: Every MAV_RESULT but IN_PROGRESS ends a command (ACCEPTED, TEMPORARILY_REJECTED,
#: DENIED, UNSUPPORTED, FAILED, CANCELLED = 6, COMMAND_LONG_ONLY, COMMAND_INT_ONLY).
FINAL_RESULTS = frozenset(range(256)) - {mav2.MAV_RESULT_IN_PROGRESS}


class NoReply(LinkError):
    """The appliance did not answer a request in time (after every retry)."""

    code = "no-reply"


class UnknownParam(LinkError):
    """The appliance answered that it has no parameter of that name: a refusal."""

    code = "unknown-param"


def unknown_param_text(texts: list[str], name: str) -> str | None:
    """The appliance's STATUSTEXT saying it has no parameter ``name``, if one came."""
    needle = f"unknown parameter {name!r}"
    return next((t for t in texts if needle in t), None)


def enum_name(enum: str, value: int, prefix: str = "") -> str:
    """The dialect's name for ``value`` of ``enum`` without ``prefix``; the number if unknown."""
    table = mav2.enums.get(enum)
    entry = None if table is None else table.get(value)
    return str(value) if entry is None else entry.name.removeprefix(prefix)


def command_params(name: str, value: float | str | None = None) -> tuple[int, list[float]]:
    """(MAV_CMD, param1..) for a command by its CLI name; LinkError for a bad name or value.

    ``set-force N`` needs a finite N > 0; ``arm [N]`` sets the force first; ``set-zero
    [position|force]`` defaults to ``position``.
    """
    if name not in COMMANDS:
        raise LinkError(f"unknown command {name!r}: one of {', '.join(COMMANDS)}")
    if name == "set-zero":
        target = "position" if value is None else str(value)
        if target not in ZERO_TARGETS:
            raise LinkError(f"set-zero takes 'position' or 'force', not {target!r}")
        return COMMANDS[name], [float(ZERO_TARGETS[target])]
    if name in ("set-force", "arm"):
        if value is None and name == "arm":
            return COMMANDS[name], []
        try:
            newtons = float(value) if value is not None else math.nan
        except ValueError:
            newtons = math.nan
        if not (math.isfinite(newtons) and newtons > 0):
            raise LinkError(f"{name} needs a force in newtons > 0, not {value!r}")
        return COMMANDS[name], [newtons]
    if value is not None:
        raise LinkError(f"{name} takes no value, got {value!r}")
    return COMMANDS[name], []


def float32(value: float) -> float:
    """``value`` as MAVLink's float fields carry it."""
    result: float = struct.unpack("<f", struct.pack("<f", value))[0]
    return result


@dataclass(frozen=True, slots=True)
class CommandResult:
    """How a command ended: ``result`` is a MAV_RESULT, or None when no final ack came."""

    device: str
    name: str
    command: int
    request_id: int
    result: int | None
    reason: int  # COMMAND_ACK.progress: a QDD_CMD_REASON for refusals
    text: str  # the appliance's STATUSTEXT about it, if any
    attempts: int
    rtt_s: float  # first send to final ack (NaN without one)
    in_progress: bool  # an IN_PROGRESS ack was seen
    profile_id: int = 0  # a PLAY_PROFILE's: QDD_PROBE_STATE.profile_id while it plays

    @property
    def accepted(self) -> bool:
        return self.result == mav2.MAV_RESULT_ACCEPTED

    @property
    def outcome(self) -> str:
        """``ACCEPTED``, ``DENIED``, ... or ``NO_ACK``."""
        if self.result is None:
            return "NO_ACK"
        return enum_name("MAV_RESULT", self.result, "MAV_RESULT_")

    def describe(self) -> str:
        """One line for people."""
        what = f"{self.name} #{self.request_id} on {self.device}: {self.outcome}"
        if self.result is None:
            return f"{what} (no final ack after {self.attempts} attempts)"
        if not self.accepted and self.reason:
            what += f" ({enum_name('QDD_CMD_REASON', self.reason, 'QDD_CMD_REASON_')})"
        return f"{what}: {self.text}" if self.text else what


@dataclass(frozen=True, slots=True)
class ParamValue:
    """One PARAM_VALUE."""

    name: str
    value: float
    type: int  # MAV_PARAM_TYPE
    index: int
    count: int


@dataclass(frozen=True, slots=True)
class ParamSetResult:
    """A PARAM_SET's outcome: the value the appliance holds now, and why if refused."""

    name: str
    requested: float
    value: float
    accepted: bool
    text: str
    attempts: int


def param_id(name: str) -> bytes:
    """A PARAM_* message's param_id field for ``name``; LinkError if it cannot be one."""
    raw = name.encode("ascii", errors="replace")
    if not raw or len(raw) > PARAM_ID_LEN:
        raise LinkError(f"parameter name {name!r} must be 1..{PARAM_ID_LEN} ASCII characters")
    return raw


def pick_texts(texts: list[str], rid: int) -> str:
    """The STATUSTEXTs about request ``rid`` (they name ``#rid``), else those that name
    no request at all (a text naming another request is another operator's)."""
    mine = [t for t in texts if re.search(rf"#{rid}\b", t)]
    return "; ".join(mine or [t for t in texts if not re.search(r"#\d+", t)])


__all__ = ["COMMANDS", "FINAL_RESULTS", "PARAM_ID_LEN", "PROFILE_ACTION", "ZERO_TARGETS",
           "CommandResult",
           "NoReply", "ParamSetResult", "ParamValue", "UnknownParam", "command_params",
           "enum_name", "float32", "param_id", "pick_texts", "unknown_param_text"]
