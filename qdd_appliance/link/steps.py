"""What a received COMMAND_LONG asks of the appliance: its :class:`Step` s, or why not.

Pure code over one message. Which commands (``MAV_CMD``):

=============================  ==========================================================
``MAV_CMD_QDD_ARM``            ``arm``; param1 > 0 first sets the force (``set_force``),
                               then arms only if that was accepted; 0 or NaN keeps it
``MAV_CMD_QDD_DISARM``         ``disarm``
``MAV_CMD_QDD_SET_FORCE``      ``set_force`` param1 N (finite, > 0; the ceiling is the
                               appliance's); param2 (ramp) is ignored: the setpoint steps
``MAV_CMD_QDD_RELEASE``        ``release``
``MAV_CMD_QDD_RETRACT``        ``retract``
``MAV_CMD_QDD_ESTOP``          ``estop``: never expires, needs nothing else
``MAV_CMD_QDD_RESET_FAULT``    ``reset``
``MAV_CMD_QDD_SET_ZERO``       ``set_zero`` for param1 = 2 (position); 1 (force tare) is
                               not supported here: DENIED, QDD_CMD_REASON_RANGE
``MAV_CMD_QDD_PLAY_PROFILE``   ``profile`` param1 (the profile id, 1..65534; param2 the CRC,
                               0..65535): the uploaded profile (:mod:`.profileupload`),
                               to ``submit_profile``
``MAV_CMD_QDD_STOP_PROFILE``   ``profile_stop``: ``submit_profile(None)``
``MAV_CMD_COMPONENT_ARM_DISARM``  stock: param1 1 ``arm``, 0 ``disarm`` (param2's
                               "force" code is ignored: no check is ever bypassed)
``MAV_CMD_DO_FLIGHTTERMINATION``  stock: param1 > 0.5 ``estop`` (MAVLink's "stop the
                               actuators now, irreversibly"), like QDD_ESTOP
=============================  ==========================================================

Anything else is ``MAV_RESULT_UNSUPPORTED``. Params 5-7 are ours for every command,
stock ones included (common.xml leaves them empty for both): request id and expiry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .dialect import qdd as mav2

CommandLong = mav2.MAVLink_command_long_message

ESTOP_COMMANDS = frozenset({mav2.MAV_CMD_QDD_ESTOP, mav2.MAV_CMD_DO_FLIGHTTERMINATION})
#: Commands of one kind supersede each other while time-tagged and waiting: arming and
#: disarming are one intent, so are playing and stopping a profile; every other command
#: is a kind of its own.
_ARMING = frozenset({mav2.MAV_CMD_QDD_ARM, mav2.MAV_CMD_QDD_DISARM,
                     mav2.MAV_CMD_COMPONENT_ARM_DISARM})
_PROFILE = frozenset({mav2.MAV_CMD_QDD_PLAY_PROFILE, mav2.MAV_CMD_QDD_STOP_PROFILE})
PROFILE_STEP, PROFILE_STOP_STEP = "profile", "profile_stop"


def command_kind(command: int) -> int:
    """The kind of ``command`` (a MAV_CMD standing for it) for superseding."""
    if command in _ARMING:
        return mav2.MAV_CMD_QDD_ARM
    return mav2.MAV_CMD_QDD_PLAY_PROFILE if command in _PROFILE else command


def _whole(v: float, lo: int, hi: int) -> bool:
    return math.isfinite(v) and v == math.floor(v) and lo <= v <= hi


@dataclass(frozen=True, slots=True)
class Step:
    """One appliance command (:meth:`Appliance.submit`)."""

    command: str
    value: float = math.nan


def command_name(command: int) -> str:
    """``ARM`` for MAV_CMD_QDD_ARM, ``COMPONENT_ARM_DISARM`` for a stock one."""
    entry = mav2.enums["MAV_CMD"].get(command)
    if entry is None or command == mav2.MAV_CMD_ENUM_END:
        return f"command {command}"
    return entry.name.removeprefix("MAV_CMD_QDD_").removeprefix("MAV_CMD_")


def classify_refusal(step: Step, reason: str) -> tuple[int, int]:
    """(MAV_RESULT, QDD_CMD_REASON) for the loop's refusal of ``step``."""
    if "failed" in reason:
        return mav2.MAV_RESULT_FAILED, mav2.QDD_CMD_REASON_NONE
    if step.command == "set_force":
        return mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_RANGE
    if step.command == "reset" and reason.startswith("cause not cleared"):
        return mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_FAULT
    if step.command == PROFILE_STEP and not reason.startswith("a profile needs"):
        return mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_RANGE
    return mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_STATE


def steps_for(msg: CommandLong) -> tuple[tuple[Step, ...], str]:
    """The appliance steps for a command, or ``()`` and why not ("unsupported" or a
    range problem)."""
    cmd, p1 = int(msg.command), float(msg.param1)
    simple = {
        mav2.MAV_CMD_QDD_DISARM: "disarm", mav2.MAV_CMD_QDD_RELEASE: "release",
        mav2.MAV_CMD_QDD_RETRACT: "retract", mav2.MAV_CMD_QDD_ESTOP: "estop",
        mav2.MAV_CMD_QDD_RESET_FAULT: "reset",
        mav2.MAV_CMD_QDD_STOP_PROFILE: PROFILE_STOP_STEP,
    }
    if cmd in simple:
        return (Step(simple[cmd]),), ""
    if cmd == mav2.MAV_CMD_QDD_ARM:
        if math.isnan(p1) or p1 == 0.0:
            return (Step("arm"),), ""
        if not (math.isfinite(p1) and p1 > 0.0):
            return (), f"force {p1:g} N is not a positive number"
        return (Step("set_force", p1), Step("arm")), ""
    if cmd == mav2.MAV_CMD_QDD_SET_FORCE:
        if not (math.isfinite(p1) and p1 > 0.0):
            return (), f"force {p1:g} N is not a positive number"
        return (Step("set_force", p1),), ""
    if cmd == mav2.MAV_CMD_QDD_PLAY_PROFILE:
        p2 = float(msg.param2)
        if not _whole(p1, 1, 65534):
            return (), f"profile id {p1:g} is not a whole number in 1..65534"
        if not _whole(p2, 0, 65535):
            return (), f"CRC {p2:g} is not a whole number in 0..65535"
        return (Step(PROFILE_STEP, p1),), ""
    if cmd == mav2.MAV_CMD_QDD_SET_ZERO:
        if p1 == mav2.QDD_ZERO_TARGET_POSITION:
            return (Step("set_zero"),), ""
        if p1 == mav2.QDD_ZERO_TARGET_FORCE:
            return (), "force tare is not supported; target 2 (position) is"
        return (), f"target {p1:g} is not 2 (position)"
    if cmd == mav2.MAV_CMD_COMPONENT_ARM_DISARM:
        if p1 in (0.0, 1.0):
            return (Step("arm" if p1 == 1.0 else "disarm"),), ""
        return (), f"param1 {p1:g} is neither 1 (arm) nor 0 (disarm)"
    if cmd == mav2.MAV_CMD_DO_FLIGHTTERMINATION:
        if p1 > 0.5:
            return (Step("estop"),), ""
        return (), f"param1 {p1:g}: termination needs > 0.5"
    return (), "unsupported"


__all__ = ["ESTOP_COMMANDS", "PROFILE_STEP", "PROFILE_STOP_STEP", "CommandLong", "Step",
           "classify_refusal", "command_kind", "command_name", "steps_for"]
