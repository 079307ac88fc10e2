"""The command gate: a received COMMAND_LONG becomes appliance commands, or a refusal.

Pure code; time (Unix seconds, the clock the expiry is written in) is passed in.

Which commands (``MAV_CMD``):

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
``MAV_CMD_COMPONENT_ARM_DISARM``  stock: param1 1 ``arm``, 0 ``disarm`` (param2's
                               "force" code is ignored: no check is ever bypassed)
``MAV_CMD_DO_FLIGHTTERMINATION``  stock: param1 > 0.5 ``estop`` (MAVLink's "stop the
                               actuators now, irreversibly"), like QDD_ESTOP
=============================  ==========================================================

Anything else is ``MAV_RESULT_UNSUPPORTED``. Params 5-7 are ours for every command,
stock ones included (common.xml leaves them empty for both): request id and expiry.

Expiry: ``decode_expiry(param6, param7)``; missing or malformed, or further ahead
than ``max_ahead_s`` -> DENIED, ``QDD_CMD_REASON_NO_EXPIRY``; past when it arrives ->
DENIED, ``QDD_CMD_REASON_EXPIRED`` (the STATUSTEXT says "expired"). Emergency stops
(QDD_ESTOP, DO_FLIGHTTERMINATION) are executed regardless.

Exactly once: a command with a request id (param5) is keyed by ``(sender sysid,
sender compid, request id, command)``; ``confirmation`` is not part of the key, so a
retry is the same command. A repeat of an answered command gets the *same* ACK again
(its first result, refusals included) and is not executed again. A repeat while the
first copy is still waiting for the control loop gets ``MAV_RESULT_IN_PROGRESS``
(progress 255, "unknown"): MAVLink's "being executed, a final ACK follows"; unlike
TEMPORARILY_REJECTED it does not invite the sender to give up on a command that is
going to run. A sender that wants to try again after a refusal uses a new request
id. Request id 0 means none: such copies are not recognised and each one executes.

Memory: each answered command is kept until its expiry has passed (after which a
copy would be refused as expired anyway), so within ``memory`` entries exactly-once
holds for every command with an expiry; beyond that the oldest answers are
forgotten and counted (``forgotten_early``). Expiry-less emergency stops are kept
``retain_s``. At most ``memory`` commands may wait for the loop at once; more are
TEMPORARILY_REJECTED (``QDD_CMD_REASON_BUSY``). The memory survives a restart:
:meth:`CommandGate.remembered` and :meth:`CommandGate.restore` (the link service keeps
it in its replay state file); a command that was still running is restored as FAILED
("outcome unknown"), so a copy of it is never executed a second time.

Results: ACCEPTED; DENIED with a ``QDD_CMD_REASON`` in ``progress`` (the loop's
refusals are classified by command: ``set_force`` RANGE, ``reset`` FAULT when the
cause persists, otherwise STATE); FAILED when the appliance accepted but could not do
it ("... failed"), or when the loop did not answer within ``pending_timeout_s``
(:meth:`CommandGate.overdue`; if a verdict still comes, the true ACK follows, as the
command may have run). Every ACK echoes the request id in ``result_param2``; the
reason text of every refusal (and any note on an acceptance) is for a STATUSTEXT.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

from ..safety.machine import Verdict
from .dialect import qdd as mav2
from .frames import command_ack, decode_expiry, decode_request_id

CommandLong = mav2.MAVLink_command_long_message

#: progress value of an IN_PROGRESS ack: unknown progress.
PROGRESS_UNKNOWN = 255
DEFAULT_MEMORY = 256
DEFAULT_MAX_AHEAD_S = 3600.0
DEFAULT_RETAIN_S = 600.0
DEFAULT_PENDING_TIMEOUT_S = 2.0
#: Answered commands are kept this long past their expiry (rounding of the expiry).
KEEP_MARGIN_S = 1.0

ESTOP_COMMANDS = frozenset({mav2.MAV_CMD_QDD_ESTOP, mav2.MAV_CMD_DO_FLIGHTTERMINATION})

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
}

CommandKey = tuple[int, int, int, int]  # sender sysid, sender compid, request id, command


@dataclass(frozen=True, slots=True)
class Step:
    """One appliance command (:meth:`Appliance.submit`)."""

    command: str
    value: float = math.nan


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
    refused: dict[str, int] = field(default_factory=dict)  # by reason

    def refuse(self, reason: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1


@dataclass(slots=True)
class _Pending:
    key: CommandKey | None
    template: Ack  # command, request id, sender; result filled in later
    steps: tuple[Step, ...]
    keep_until: float
    received: float
    next_step: int = 1
    overdue: bool = False


@dataclass(slots=True)
class _Answer:
    ack: Ack | None  # None while pending
    keep_until: float
    token: int = 0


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
    return mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_STATE


def _steps_for(msg: CommandLong) -> tuple[tuple[Step, ...], str]:
    """The appliance steps for a command, or ``()`` and why not ("unsupported" or a
    range problem)."""
    cmd, p1 = int(msg.command), float(msg.param1)
    simple = {
        mav2.MAV_CMD_QDD_DISARM: "disarm", mav2.MAV_CMD_QDD_RELEASE: "release",
        mav2.MAV_CMD_QDD_RETRACT: "retract", mav2.MAV_CMD_QDD_ESTOP: "estop",
        mav2.MAV_CMD_QDD_RESET_FAULT: "reset",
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


class CommandGate:
    """Turns COMMAND_LONGs addressed to ``system_id``/``component_id`` (or broadcast, 0)
    into :class:`Decision` s; see the module for the rules. Not thread-safe: one
    thread (the link service's) calls it."""

    def __init__(self, system_id: int, component_id: int, *, memory: int = DEFAULT_MEMORY,
                 max_ahead_s: float = DEFAULT_MAX_AHEAD_S,
                 retain_s: float = DEFAULT_RETAIN_S) -> None:
        if memory < 1:
            raise ValueError(f"memory must be at least 1, not {memory}")
        self.system_id = system_id
        self.component_id = component_id
        self.memory = memory
        self.max_ahead_s = max_ahead_s
        self.retain_s = retain_s
        self.counters = GateCounters()
        #: the last command answered: (MAV_CMD, request id, MAV_RESULT), for QDD_HIGH_LATENCY
        self.last: tuple[int, int, int] = (0, 0, mav2.MAV_RESULT_ACCEPTED)
        self._answers: OrderedDict[CommandKey, _Answer] = OrderedDict()
        self._pending: dict[int, _Pending] = {}
        self._token = 0
        #: counts changes of the remembered answers (the replay state saves on a change)
        self.changes = 0

    @property
    def pending(self) -> int:
        return len(self._pending)

    # -- receiving ---------------------------------------------------------------------

    def receive(self, msg: CommandLong, now: float) -> Decision | None:
        """The decision for a COMMAND_LONG received at Unix time ``now``; None when it
        is addressed to somebody else (ignored, counted)."""
        self.counters.received += 1
        if not (msg.target_system in (0, self.system_id)
                and msg.target_component in (0, self.component_id)):
            self.counters.not_for_us += 1
            return None
        self._prune(now)
        cmd, rid = int(msg.command), decode_request_id(float(msg.param5))
        template = Ack(cmd, mav2.MAV_RESULT_ACCEPTED, mav2.QDD_CMD_REASON_NONE, rid,
                       msg.get_srcSystem(), msg.get_srcComponent())
        key: CommandKey | None = (template.target_system, template.target_component, rid,
                                  cmd) if rid else None
        if key is not None and key in self._answers:
            return Decision(ack=self._repeat(self._answers[key], template))
        steps, problem = _steps_for(msg)
        if problem == "unsupported":
            return self._refuse(key, template, mav2.MAV_RESULT_UNSUPPORTED,
                                mav2.QDD_CMD_REASON_NONE, "unsupported", now, now)
        expiry, late = self._check_expiry(msg, cmd, now)
        keep = now + self.retain_s if expiry is None else max(expiry, now)
        if late:
            reason = mav2.QDD_CMD_REASON_EXPIRED if "expired" in late else \
                mav2.QDD_CMD_REASON_NO_EXPIRY
            return self._refuse(key, template, mav2.MAV_RESULT_DENIED, reason, late, now, keep)
        if problem:
            return self._refuse(key, template, mav2.MAV_RESULT_DENIED,
                                mav2.QDD_CMD_REASON_RANGE, problem, now, keep)
        if len(self._pending) >= self.memory:
            self.counters.refuse("busy")  # not remembered: a later copy may run
            return Decision(ack=self._ack(template, mav2.MAV_RESULT_TEMPORARILY_REJECTED,
                                          mav2.QDD_CMD_REASON_BUSY, "too many commands pending"))
        return self._admit(key, template, steps, keep, now)

    def _check_expiry(self, msg: CommandLong, cmd: int, now: float) -> tuple[float | None, str]:
        """(the expiry, "" or why the command must not run)."""
        expiry = decode_expiry(float(msg.param6), float(msg.param7))
        if cmd in ESTOP_COMMANDS:
            return expiry, ""
        if expiry is None:
            return None, "no expiry (params 6, 7) or a malformed one"
        if expiry < now:
            return expiry, f"expired {now - expiry:.1f} s ago"
        if expiry > now + self.max_ahead_s:
            return expiry, f"expiry {expiry - now:.0f} s ahead, more than {self.max_ahead_s:g} s"
        return expiry, ""

    def _repeat(self, answer: _Answer, template: Ack) -> Ack:
        if answer.ack is not None:
            self.counters.reacked += 1
            return answer.ack
        self.counters.in_progress += 1
        return Ack(template.command, mav2.MAV_RESULT_IN_PROGRESS, PROGRESS_UNKNOWN,
                   template.request_id, template.target_system, template.target_component)

    def _refuse(self, key: CommandKey | None, template: Ack, result: int, reason: int,
                why: str, now: float, keep: float) -> Decision:
        name = REASON_NAMES[reason] if result == mav2.MAV_RESULT_DENIED else "unsupported"
        self.counters.refuse(name)
        ack = self._ack(template, result, reason, why)
        self._remember(key, _Answer(ack, keep + KEEP_MARGIN_S), now)
        self.last = (ack.command, ack.request_id, ack.result)
        return Decision(ack=ack)

    def _admit(self, key: CommandKey | None, template: Ack, steps: tuple[Step, ...],
               keep: float, now: float) -> Decision:
        self._token += 1
        token = self._token
        self._pending[token] = _Pending(key, template, steps, keep + KEEP_MARGIN_S, now)
        self._remember(key, _Answer(None, keep + KEEP_MARGIN_S, token), now)
        self.counters.executed += 1
        return Decision(token=token, step=steps[0])

    # -- the loop's verdicts -----------------------------------------------------------

    def advance(self, token: int, verdict: Verdict, now: float) -> Step | Ack | None:
        """The loop's verdict on the current step of ``token``: the next step to submit,
        or the final ACK (None for an unknown token)."""
        p = self._pending.get(token)
        if p is None:
            return None
        step = p.steps[p.next_step - 1]
        if verdict.accepted and p.next_step < len(p.steps):
            p.next_step += 1
            return p.steps[p.next_step - 1]
        del self._pending[token]
        if verdict.accepted:
            self.counters.accepted += 1
            ack = self._ack(p.template, mav2.MAV_RESULT_ACCEPTED, mav2.QDD_CMD_REASON_NONE,
                            verdict.reason)
        else:
            result, reason = classify_refusal(step, verdict.reason)
            self.counters.refuse(REASON_NAMES[reason] if result == mav2.MAV_RESULT_DENIED
                                 else "failed")
            ack = self._ack(p.template, result, reason, verdict.reason)
        if p.overdue:
            self.counters.late += 1
            ack = Ack(ack.command, ack.result, ack.reason, ack.request_id, ack.target_system,
                      ack.target_component, f"late: {ack.text}" if ack.text else "late")
        if p.key is not None:
            self._answers[p.key] = _Answer(ack, p.keep_until)
            self.changes += 1
        self.last = (ack.command, ack.request_id, ack.result)
        return ack

    def overdue(self, now: float, timeout_s: float = DEFAULT_PENDING_TIMEOUT_S) -> list[Ack]:
        """FAILED for every command the loop has not answered within ``timeout_s``
        (each once; a verdict that still comes is answered truthfully, marked late)."""
        out: list[Ack] = []
        for p in self._pending.values():
            if not p.overdue and now - p.received > timeout_s:
                p.overdue = True
                self.counters.overdue += 1
                self.counters.refuse("failed")
                ack = self._ack(p.template, mav2.MAV_RESULT_FAILED, mav2.QDD_CMD_REASON_NONE,
                                f"not executed within {timeout_s:g} s: is the loop running?")
                if p.key is not None:
                    self._answers[p.key] = _Answer(ack, p.keep_until)
                    self.changes += 1
                out.append(ack)
        return out

    def abandon(self) -> list[Ack]:
        """FAILED for everything still pending (the service is closing)."""
        out = [self._ack(p.template, mav2.MAV_RESULT_FAILED, mav2.QDD_CMD_REASON_NONE,
                         "the link closed before the appliance answered")
               for p in self._pending.values() if not p.overdue]
        self._pending.clear()
        return out

    # -- memory ------------------------------------------------------------------------

    def remembered(self, now: float) -> list[tuple[CommandKey, float, Ack | None]]:
        """Every remembered command: (key, keep until (Unix s), its ACK or None while it
        runs), oldest first; what :meth:`restore` takes back after a restart."""
        self._prune(now)
        return [(k, a.keep_until, a.ack) for k, a in self._answers.items()]

    def restore(self, entries: list[tuple[CommandKey, float, Ack | None]],
                now: float) -> None:
        """Remember ``entries`` (from :meth:`remembered` before a restart); one that was
        still running is answered FAILED from now on: it may have run, so it never
        runs again."""
        for key, keep_until, ack in entries:
            if keep_until < now or key in self._answers:
                continue
            if ack is None:
                template = Ack(key[3], mav2.MAV_RESULT_FAILED, mav2.QDD_CMD_REASON_NONE,
                               key[2], key[0], key[1])
                ack = self._ack(template, mav2.MAV_RESULT_FAILED, mav2.QDD_CMD_REASON_NONE,
                                "outcome unknown: the appliance restarted before answering")
            self._answers[key] = _Answer(ack, keep_until)
        self._prune(now)

    def _ack(self, template: Ack, result: int, reason: int, why: str) -> Ack:
        verb = {mav2.MAV_RESULT_ACCEPTED: "accepted", mav2.MAV_RESULT_DENIED: "refused",
                mav2.MAV_RESULT_FAILED: "failed",
                mav2.MAV_RESULT_TEMPORARILY_REJECTED: "rejected for now",
                mav2.MAV_RESULT_UNSUPPORTED: "refused"}.get(result, "")
        rid = f" #{template.request_id}" if template.request_id else ""
        text = f"{command_name(template.command)}{rid} {verb}: {why}" if why else ""
        return Ack(template.command, result, reason, template.request_id,
                   template.target_system, template.target_component, text)

    def _remember(self, key: CommandKey | None, answer: _Answer, now: float) -> None:
        if key is None:
            return
        self._answers[key] = answer
        self._answers.move_to_end(key)
        self.changes += 1
        self._prune(now)

    def _prune(self, now: float) -> None:
        """Forget answers past their keep time; then the oldest answers beyond ``memory``
        (pending ones are never forgotten)."""
        for key in [k for k, a in self._answers.items()
                    if a.ack is not None and a.keep_until < now]:
            del self._answers[key]
        excess = len(self._answers) - self.memory
        if excess <= 0:
            return
        for key in [k for k, a in self._answers.items() if a.ack is not None][:excess]:
            del self._answers[key]
            self.counters.forgotten_early += 1


__all__ = ["ESTOP_COMMANDS", "PROGRESS_UNKNOWN", "REASON_NAMES", "Ack", "CommandGate",
           "CommandKey", "Decision", "GateCounters", "Step", "classify_refusal",
           "command_name"]
