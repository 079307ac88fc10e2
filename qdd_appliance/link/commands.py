"""The command gate: a received COMMAND_LONG becomes appliance commands, or a refusal.

Pure code; time (Unix seconds, the clock the expiry is written in) is passed in.

Which commands, and what each asks of the appliance: :mod:`.steps`; the answers
(:class:`~.acks.Ack`, :class:`~.acks.Decision`): :mod:`.acks`.

Expiry: ``decode_expiry(param6, param7)``; missing or malformed, or further ahead
than ``max_ahead_s`` -> DENIED, ``QDD_CMD_REASON_NO_EXPIRY``; past when it arrives ->
DENIED, ``QDD_CMD_REASON_EXPIRED`` (the STATUSTEXT says "expired"). Emergency stops
(QDD_ESTOP, DO_FLIGHTTERMINATION) are executed regardless.

Time tags (params 3, 4, encoded as the expiry; not for an emergency stop): a command
whose "not before" time is still ahead waits in the gate, answered IN_PROGRESS, and
is handed to the appliance at that time (:meth:`CommandGate.due`); its final ACK
follows the loop's verdict. A newer command of the same kind
(:func:`~.steps.command_kind`: arming and disarming are one) received while it waits
supersedes it: the waiting one is answered DENIED, ``QDD_CMD_REASON_SUPERSEDED``
(common.xml here has no MAV_RESULT_CANCELLED), and never runs; an emergency stop
cancels every waiting command. A tag past the expiry, or a malformed one, is DENIED
(RANGE). Over a 20-60 s link the operator's latest intent
wins and nothing stale runs.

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
from dataclasses import dataclass, replace

from ..safety.machine import Verdict
from .acks import PROGRESS_UNKNOWN, REASON_NAMES, Ack, CommandKey, Decision, GateCounters
from .builders import decode_expiry, decode_request_id
from .dialect import qdd as mav2
from .steps import (
    ESTOP_COMMANDS,
    CommandLong,
    Step,
    classify_refusal,
    command_kind,
    command_name,
    steps_for,
)

DEFAULT_MEMORY = 256
DEFAULT_MAX_AHEAD_S = 3600.0
DEFAULT_RETAIN_S = 600.0
DEFAULT_PENDING_TIMEOUT_S = 2.0
#: Answered commands are kept this long past their expiry (rounding of the expiry).
KEEP_MARGIN_S = 1.0


@dataclass(slots=True)
class _Pending:
    key: CommandKey | None
    template: Ack  # command, request id, sender; result filled in later
    steps: tuple[Step, ...]
    keep_until: float
    received: float
    next_step: int = 1
    overdue: bool = False
    due: float | None = None  # time-tagged and waiting until then (Unix s); None: handed over
    kind: int = 0  # steps.command_kind


@dataclass(slots=True)
class _Answer:
    ack: Ack | None  # None while pending
    keep_until: float
    token: int = 0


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

    def waiting(self, token: int) -> bool:
        """Whether ``token``'s command is still pending (time-tagged, or with the loop)."""
        return token in self._pending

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
        steps, problem = steps_for(msg)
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
        tag, bad = self._time_tag(msg, cmd, expiry)
        if bad:
            return self._refuse(key, template, mav2.MAV_RESULT_DENIED,
                                mav2.QDD_CMD_REASON_RANGE, bad, now, keep)
        superseded = self._supersede(None if cmd in ESTOP_COMMANDS else command_kind(cmd),
                                     template, now)
        decision = self._admit(key, template, steps, keep, now,
                               due=tag if tag is not None and tag > now else None)
        return replace(decision, superseded=superseded)

    @staticmethod
    def _time_tag(msg: CommandLong, cmd: int, expiry: float | None
                  ) -> tuple[float | None, str]:
        """(the "not before" time or None, "" or why it is refused)."""
        p3, p4 = float(msg.param3), float(msg.param4)
        if cmd in ESTOP_COMMANDS or math.isnan(p3) or math.isnan(p4) or (p3 == p4 == 0):
            return None, ""
        tag = decode_expiry(p3, p4)
        if tag is None:
            return None, f"time tag (params 3, 4: {p3:g}, {p4:g}) is malformed"
        if expiry is not None and tag >= expiry:
            return None, "time tag at or after the expiry: it could never run"
        return tag, ""

    def _supersede(self, kind: int | None, by: Ack, now: float) -> tuple[Ack, ...]:
        """DENIED (SUPERSEDED) for every waiting command of ``kind`` (None: every one)."""
        rid = f" #{by.request_id}" if by.request_id else ""
        why = "cancelled by an emergency stop" if kind is None else \
            f"superseded by {command_name(by.command)}{rid}"
        out = []
        for token, p in list(self._pending.items()):
            if p.due is None or (kind is not None and p.kind != kind):
                continue
            del self._pending[token]
            self.counters.superseded += 1
            ack = self._ack(p.template, mav2.MAV_RESULT_DENIED,
                            mav2.QDD_CMD_REASON_SUPERSEDED, why)
            if p.key is not None:
                self._answers[p.key] = _Answer(ack, p.keep_until)
                self.changes += 1
            out.append(ack)
        return tuple(out)

    def due(self, now: float) -> list[tuple[int, Step]]:
        """The time-tagged commands whose time has come: (token, first step) to submit."""
        out = []
        for token, p in self._pending.items():
            if p.due is not None and p.due <= now:
                p.due, p.received = None, now  # the loop's timeout runs from now
                self.counters.executed += 1
                out.append((token, p.steps[0]))
        return out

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
               keep: float, now: float, *, due: float | None = None) -> Decision:
        self._token += 1
        token = self._token
        self._pending[token] = _Pending(key, template, steps, keep + KEEP_MARGIN_S, now,
                                        due=due, kind=command_kind(template.command))
        self._remember(key, _Answer(None, keep + KEEP_MARGIN_S, token), now)
        if due is not None:  # waits for its time: "being executed, a final ACK follows"
            self.counters.queued += 1
            return Decision(ack=Ack(template.command, mav2.MAV_RESULT_IN_PROGRESS,
                                    PROGRESS_UNKNOWN, template.request_id,
                                    template.target_system, template.target_component,
                                    f"{command_name(template.command)} waits for its time "
                                    f"tag ({due - now:.1f} s)"), token=token)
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
            if p.due is None and not p.overdue and now - p.received > timeout_s:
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


__all__ = ["DEFAULT_MEMORY", "DEFAULT_PENDING_TIMEOUT_S", "CommandGate"]
