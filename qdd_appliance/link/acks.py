"""What the command gate answers: :class:`Ack` (a COMMAND_ACK and its text),
:class:`Decision` (answer now, or run a step), and the gate's counters."""

from __future__ import annotations

from dataclasses import dataclass, field

from .builders import command_ack
from .dialect import qdd as mav2
from .steps import Step

#: progress value of an IN_PROGRESS ack: unknown progress.
PROGRESS_UNKNOWN = 255

#: MAV_SEVERITY of the STATUSTEXT that goes with each result.
_SEVERITY = {
    mav2.MAV_RESULT_ACCEPTED: mav2.MAV_SEVERITY_INFO,
    mav2.MAV_RESULT_IN_PROGRESS: mav2.MAV_SEVERITY_INFO,
    mav2.MAV_RESULT_TEMPORARILY_REJECTED: mav2.MAV_SEVERITY_WARNING,
    mav2.MAV_RESULT_DENIED: mav2.MAV_SEVERITY_WARNING,
    mav2.MAV_RESULT_UNSUPPORTED: mav2.MAV_SEVERITY_WARNING,
    mav2.MAV_RESULT_FAILED: mav2.MAV_SEVERITY_ERROR,
}

#: Names of the refusal counters, by QDD_CMD_REASON.
REASON_NAMES = {
    mav2.QDD_CMD_REASON_NONE: "none",
    mav2.QDD_CMD_REASON_EXPIRED: "expired",
    mav2.QDD_CMD_REASON_NO_EXPIRY: "no_expiry",
    mav2.QDD_CMD_REASON_STATE: "state",
    mav2.QDD_CMD_REASON_RANGE: "range",
    mav2.QDD_CMD_REASON_FAULT: "fault",
    mav2.QDD_CMD_REASON_BUSY: "busy",
    mav2.QDD_CMD_REASON_SUPERSEDED: "superseded",
}

CommandKey = tuple[int, int, int, int]  # sender sysid, sender compid, request id, command


@dataclass(frozen=True, slots=True)
class Ack:
    """A COMMAND_ACK to send, and the text for its STATUSTEXT ("" for none)."""

    command: int
    result: int
    reason: int  # COMMAND_ACK.progress: a QDD_CMD_REASON, or 255 while IN_PROGRESS
    request_id: int
    target_system: int
    target_component: int
    text: str = ""

    @property
    def severity(self) -> int:
        return _SEVERITY.get(self.result, mav2.MAV_SEVERITY_WARNING)

    def message(self) -> mav2.MAVLink_command_ack_message:
        return command_ack(self.command, self.result, target_system=self.target_system,
                           target_component=self.target_component, progress=self.reason,
                           result_param2=self.request_id)


@dataclass(frozen=True, slots=True)
class Decision:
    """What to do with a received command: answer ``ack`` now, or submit ``step`` and
    report the loop's verdict with :meth:`CommandGate.advance` (``token``), which hands
    out the next step of a command that has several, or the final ACK."""

    ack: Ack | None = None
    token: int = 0
    step: Step | None = None
    #: waiting commands this one superseded (DENIED, SUPERSEDED), to be answered first
    superseded: tuple[Ack, ...] = ()


@dataclass(slots=True)
class GateCounters:
    received: int = 0
    not_for_us: int = 0  # addressed to another system or component: ignored
    executed: int = 0  # handed to the appliance
    accepted: int = 0
    reacked: int = 0  # repeats answered with the first result
    in_progress: int = 0  # repeats while the first copy was pending
    overdue: int = 0  # FAILED: the loop did not answer in time
    late: int = 0  # verdicts that came after an overdue FAILED
    forgotten_early: int = 0  # answers dropped from memory before their expiry
    queued: int = 0  # time-tagged: held until their time
    superseded: int = 0  # queued ones cancelled by a newer one of their kind (or an e-stop)
    refused: dict[str, int] = field(default_factory=dict)  # by reason

    def refuse(self, reason: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1



__all__ = ["PROGRESS_UNKNOWN", "REASON_NAMES", "Ack", "CommandKey", "Decision", "GateCounters"]
