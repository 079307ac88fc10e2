"""The command gate, pure: mapping, expiry, exactly-once, acks, memory; real frames."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pytest
from pymavlink.dialects.v20 import common as stock

from qdd_appliance.link.acks import PROGRESS_UNKNOWN, Ack, Decision
from qdd_appliance.link.builders import command_long
from qdd_appliance.link.commands import CommandGate
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import MavCodec
from qdd_appliance.link.steps import Step, command_name
from qdd_appliance.safety.machine import Verdict

NOW = 1_765_000_000.0
US = (1, 25)
OP = MavCodec(255, 190)
APP_RX = MavCodec(*US)


def cmd(command: int, params: Sequence[float] = (), *, rid: int = 1,
        expires_at: float | None = NOW + 30.0, confirmation: int = 0,
        sender: MavCodec = OP, target: tuple[int, int] = US,
        not_before: float | None = None) -> qdd.MAVLink_command_long_message:
    """A COMMAND_LONG as the appliance receives it: packed by ``sender``, parsed."""
    msg = command_long(command, target_system=target[0], target_component=target[1],
                       expires_at=expires_at, request_id=rid, params=params,
                       confirmation=confirmation, not_before=not_before)
    (got,) = APP_RX.parse(sender.pack(msg))
    assert isinstance(got, qdd.MAVLink_command_long_message)
    return got


def gate() -> CommandGate:
    return CommandGate(*US)


def ack_of(d: Decision | None) -> Ack:
    assert d is not None and d.ack is not None, d
    return d.ack


def run(g: CommandGate, d: Decision | None, *verdicts: Verdict) -> tuple[list[Step], Ack]:
    """Feed the loop's verdicts step by step; the steps submitted and the final ack."""
    assert d is not None and d.step is not None and d.ack is None, d
    steps, step = [d.step], d.step
    for v in verdicts:
        nxt = g.advance(d.token, v, NOW + 0.01)
        if isinstance(nxt, Step):
            steps.append(nxt)
            step = nxt
            continue
        assert nxt is not None and step is not None
        return steps, nxt
    raise AssertionError("no final ack")


@pytest.mark.parametrize(("command", "params", "steps"), [
    (qdd.MAV_CMD_QDD_ARM, (), [Step("arm")]),
    (qdd.MAV_CMD_QDD_ARM, (math.nan,), [Step("arm")]),
    (qdd.MAV_CMD_QDD_DISARM, (), [Step("disarm")]),
    (qdd.MAV_CMD_QDD_SET_FORCE, (6.5,), [Step("set_force", 6.5)]),
    (qdd.MAV_CMD_QDD_RELEASE, (), [Step("release")]),
    (qdd.MAV_CMD_QDD_RETRACT, (), [Step("retract")]),
    (qdd.MAV_CMD_QDD_ESTOP, (), [Step("estop")]),
    (qdd.MAV_CMD_QDD_RESET_FAULT, (), [Step("reset")]),
    (qdd.MAV_CMD_QDD_SET_ZERO, (qdd.QDD_ZERO_TARGET_POSITION,), [Step("set_zero")]),
    (qdd.MAV_CMD_COMPONENT_ARM_DISARM, (1,), [Step("arm")]),
    (qdd.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196), [Step("disarm")]),
    (qdd.MAV_CMD_DO_FLIGHTTERMINATION, (1,), [Step("estop")]),
])
def test_commands_map_to_appliance_steps(command: int, params: tuple[float, ...],
                                         steps: list[Step]) -> None:
    g = gate()
    got, ack = run(g, g.receive(cmd(command, params, rid=9), NOW), Verdict.ok())
    assert [(s.command, s.value) if not math.isnan(s.value) else (s.command,) for s in got] \
        == [(s.command, s.value) if not math.isnan(s.value) else (s.command,) for s in steps]
    assert (ack.command, ack.result, ack.request_id) == (command, qdd.MAV_RESULT_ACCEPTED, 9)
    assert (ack.target_system, ack.target_component) == (255, 190)  # back to the sender
    assert ack.text == ""
    assert g.counters.executed == g.counters.accepted == 1


def test_arm_with_a_force_sets_it_first_and_arms_only_if_that_was_accepted() -> None:
    g = gate()
    steps, ack = run(g, g.receive(cmd(qdd.MAV_CMD_QDD_ARM, (7.0,)), NOW),
                     Verdict.ok(), Verdict.ok())
    assert [s.command for s in steps] == ["set_force", "arm"] and steps[0].value == 7.0
    assert ack.result == qdd.MAV_RESULT_ACCEPTED
    steps, ack = run(g, g.receive(cmd(qdd.MAV_CMD_QDD_ARM, (30.0,), rid=2), NOW),
                     Verdict.no("force setpoint 30 N above 14 N"))
    assert [s.command for s in steps] == ["set_force"]
    assert (ack.result, ack.reason) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_RANGE)
    assert "30 N above" in ack.text


@pytest.mark.parametrize(("command", "params"), [
    (qdd.MAV_CMD_QDD_SET_FORCE, (math.nan,)),
    (qdd.MAV_CMD_QDD_SET_FORCE, (-1.0,)),
    (qdd.MAV_CMD_QDD_SET_FORCE, (math.inf,)),
    (qdd.MAV_CMD_QDD_ARM, (-2.0,)),
    (qdd.MAV_CMD_QDD_SET_ZERO, (qdd.QDD_ZERO_TARGET_FORCE,)),
    (qdd.MAV_CMD_QDD_SET_ZERO, (0,)),
    (qdd.MAV_CMD_COMPONENT_ARM_DISARM, (2,)),
    (qdd.MAV_CMD_DO_FLIGHTTERMINATION, (0,)),
])
def test_bad_parameters_are_denied_with_range(command: int, params: tuple[float, ...]) -> None:
    g = gate()
    ack = ack_of(g.receive(cmd(command, params), NOW))
    assert (ack.result, ack.reason) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_RANGE)
    assert ack.text and g.counters.refused == {"range": 1} and g.counters.executed == 0


@pytest.mark.parametrize("command", [12345, qdd.MAV_CMD_NAV_TAKEOFF, qdd.MAV_CMD_DO_SET_MODE])
def test_unknown_commands_are_unsupported(command: int) -> None:
    g = gate()
    ack = ack_of(g.receive(cmd(command), NOW))
    assert ack.result == qdd.MAV_RESULT_UNSUPPORTED and "unsupported" in ack.text
    assert g.counters.refused == {"unsupported": 1}


def test_expired_command_is_denied_naming_expired() -> None:
    g = gate()
    ack = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_ARM, expires_at=NOW - 2.5), NOW))
    assert (ack.result, ack.reason) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_EXPIRED)
    assert "expired 2.5 s ago" in ack.text and ack.text.startswith("ARM #1 refused")
    assert ack.severity == qdd.MAV_SEVERITY_WARNING
    assert g.counters.refused == {"expired": 1} and g.counters.executed == 0


@pytest.mark.parametrize("expires_at", [None, NOW + 7200.0])
def test_missing_or_far_expiry_is_denied(expires_at: float | None) -> None:
    g = gate()
    ack = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_SET_FORCE, (5,), expires_at=expires_at), NOW))
    assert (ack.result, ack.reason) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_NO_EXPIRY)
    assert g.counters.refused == {"no_expiry": 1}


@pytest.mark.parametrize("command", [qdd.MAV_CMD_QDD_ESTOP, qdd.MAV_CMD_DO_FLIGHTTERMINATION])
@pytest.mark.parametrize("expires_at", [None, NOW - 600.0])
def test_estop_is_executed_without_or_after_its_expiry(command: int,
                                                       expires_at: float | None) -> None:
    g = gate()
    d = g.receive(cmd(command, (1,), expires_at=expires_at), NOW)
    assert d is not None and d.step == Step("estop")


def test_a_repeat_is_answered_again_and_not_executed_again() -> None:
    g = gate()
    first = g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=42), NOW)
    assert first is not None and first.step == Step("arm")
    # a retry (confirmation 1) while the loop has not answered yet: in progress
    busy = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=42, confirmation=1), NOW + 0.1))
    assert (busy.result, busy.reason, busy.request_id) == (
        qdd.MAV_RESULT_IN_PROGRESS, PROGRESS_UNKNOWN, 42)
    _, done = run(g, first, Verdict.ok())
    again = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=42, confirmation=2), NOW + 5))
    assert again == done and again.result == qdd.MAV_RESULT_ACCEPTED
    # even after the expiry has passed, the first answer stands
    late = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=42, confirmation=3), NOW + 30.5))
    assert late == done
    assert (g.counters.executed, g.counters.in_progress, g.counters.reacked) == (1, 1, 2)


def test_a_refusal_is_remembered_too() -> None:
    g = gate()
    _, no = run(g, g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=5), NOW),
                Verdict.no("arm needs STANDBY, appliance is FAULT"))
    assert (no.result, no.reason) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_STATE)
    assert ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=5, confirmation=1), NOW)) == no
    assert g.counters.executed == 1 and g.counters.refused == {"state": 1}


def test_the_key_is_sender_request_id_and_command() -> None:
    g = gate()
    other_sender = MavCodec(254, 190)
    decisions = [
        g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=3), NOW),
        g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=3, sender=other_sender), NOW),
        g.receive(cmd(qdd.MAV_CMD_QDD_RETRACT, rid=3), NOW),
        g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=4), NOW),
    ]
    assert all(d is not None and d.step is not None for d in decisions)
    assert g.counters.executed == 4


def test_without_a_request_id_every_copy_executes() -> None:
    g = gate()
    for _ in range(3):
        d = g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=0), NOW)
        assert d is not None and d.step == Step("release")
    assert g.counters.executed == 3


def test_commands_for_others_are_ignored() -> None:
    g = gate()
    assert g.receive(cmd(qdd.MAV_CMD_QDD_ESTOP, target=(7, 25)), NOW) is None
    assert g.receive(cmd(qdd.MAV_CMD_QDD_ESTOP, target=(1, 26)), NOW) is None
    d = g.receive(cmd(qdd.MAV_CMD_QDD_ESTOP, target=(0, 0)), NOW)  # broadcast
    assert d is not None and d.step == Step("estop")
    assert g.counters.not_for_us == 2


@pytest.mark.parametrize(("step", "reason", "result", "code"), [
    ("reset", "cause not cleared: motor still reports error 3",
     qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_FAULT),
    ("reset", "reset needs FAULT, appliance is STANDBY",
     qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_STATE),
    ("set_zero", "set zero failed: bus error", qdd.MAV_RESULT_FAILED, qdd.QDD_CMD_REASON_NONE),
])
def test_the_loops_refusals_are_classified(step: str, reason: str, result: int,
                                           code: int) -> None:
    g = gate()
    command = {"reset": qdd.MAV_CMD_QDD_RESET_FAULT, "set_zero": qdd.MAV_CMD_QDD_SET_ZERO}[step]
    params = (2,) if step == "set_zero" else ()
    _, ack = run(g, g.receive(cmd(command, params), NOW), Verdict.no(reason))
    assert (ack.result, ack.reason) == (result, code) and reason in ack.text


def test_accepted_with_a_note_carries_the_note() -> None:
    g = gate()
    _, ack = run(g, g.receive(cmd(qdd.MAV_CMD_QDD_DISARM), NOW), Verdict.ok("releasing first"))
    assert ack.result == qdd.MAV_RESULT_ACCEPTED
    assert ack.text == "DISARM #1 accepted: releasing first"
    assert ack.severity == qdd.MAV_SEVERITY_INFO


def test_overdue_commands_fail_and_a_late_verdict_is_still_told() -> None:
    g = gate()
    d = g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=8), NOW)
    assert d is not None and g.overdue(NOW + 1.0, 2.0) == []
    (failed,) = g.overdue(NOW + 2.5, 2.0)
    assert failed.result == qdd.MAV_RESULT_FAILED and "not executed within 2 s" in failed.text
    assert g.overdue(NOW + 3.0, 2.0) == []  # once
    assert ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=8, confirmation=1),
                            NOW + 3)) == failed
    late = g.advance(d.token, Verdict.ok(), NOW + 4)
    assert isinstance(late, Ack) and late.result == qdd.MAV_RESULT_ACCEPTED
    assert late.text.startswith("late")
    assert ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=8, confirmation=2),
                            NOW + 5)) == late
    assert (g.counters.overdue, g.counters.late) == (1, 1)


def test_abandon_fails_what_is_pending() -> None:
    g = gate()
    g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=1), NOW)
    g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=2), NOW)
    assert [a.result for a in g.abandon()] == [qdd.MAV_RESULT_FAILED] * 2
    assert g.pending == 0


def test_memory_forgets_after_expiry_and_beyond_its_size() -> None:
    g = CommandGate(*US, memory=4)
    d = g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=1, expires_at=NOW + 10), NOW)
    run(g, d, Verdict.ok())
    # after its expiry the copy is refused as expired, not executed again
    ack = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=1, expires_at=NOW + 10),
                           NOW + 20))
    assert ack.reason == qdd.QDD_CMD_REASON_EXPIRED
    for rid in range(10, 20):
        run(g, g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=rid), NOW + 20), Verdict.ok())
    assert g.counters.forgotten_early >= 6
    assert len(g._answers) <= 4


def test_pending_commands_are_bounded() -> None:
    g = CommandGate(*US, memory=2)
    g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=1), NOW)
    g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=2), NOW)
    ack = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=3), NOW))
    assert (ack.result, ack.reason) == (qdd.MAV_RESULT_TEMPORARILY_REJECTED,
                                        qdd.QDD_CMD_REASON_BUSY)
    assert g.counters.refused == {"busy": 1}


def test_ack_reads_with_stock_pymavlink() -> None:
    g = gate()
    ack = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=77, expires_at=NOW - 1), NOW))
    frame = MavCodec(*US).pack(ack.message())
    (got,) = stock.MAVLink(None).parse_buffer(frame) or []
    assert got.get_type() == "COMMAND_ACK"
    assert (got.command, got.result, got.progress, got.result_param2) == (
        qdd.MAV_CMD_QDD_ARM, stock.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_EXPIRED, 77)
    assert (got.target_system, got.target_component) == (255, 190)


def test_command_names() -> None:
    assert command_name(qdd.MAV_CMD_QDD_RESET_FAULT) == "RESET_FAULT"
    assert command_name(qdd.MAV_CMD_COMPONENT_ARM_DISARM) == "COMPONENT_ARM_DISARM"
    assert command_name(12345) == "command 12345"


# -- time tags: held until their time, superseded by a newer one of their kind -----------

def test_a_time_tagged_command_waits_in_progress_and_runs_at_its_time() -> None:
    g = gate()
    d = g.receive(cmd(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=7, expires_at=NOW + 120,
                      not_before=NOW + 40), NOW)
    ack = ack_of(d)
    assert (ack.result, ack.reason, ack.request_id) == (
        qdd.MAV_RESULT_IN_PROGRESS, PROGRESS_UNKNOWN, 7)
    assert d is not None and d.step is None and d.token
    assert g.due(NOW + 39.9) == [] and g.overdue(NOW + 39.9) == []  # waiting is not late
    again = g.receive(cmd(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=7, expires_at=NOW + 120,
                          not_before=NOW + 40, confirmation=1), NOW + 5)
    assert ack_of(again).result == qdd.MAV_RESULT_IN_PROGRESS  # a retry: the same one
    (token, step), = g.due(NOW + 40.0)
    assert token == d.token and step == Step("set_force", 6.0)
    final = g.advance(token, Verdict(True), NOW + 40.01)
    assert isinstance(final, Ack) and final.result == qdd.MAV_RESULT_ACCEPTED
    assert g.counters.queued == 1 and g.counters.executed == 1


def test_a_newer_command_of_its_kind_supersedes_a_waiting_one() -> None:
    g = gate()
    old = g.receive(cmd(qdd.MAV_CMD_QDD_SET_FORCE, (8.0,), rid=1, expires_at=NOW + 120,
                        not_before=NOW + 60), NOW)
    assert ack_of(old).result == qdd.MAV_RESULT_IN_PROGRESS
    new = g.receive(cmd(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=2), NOW + 30)
    assert new is not None and new.step == Step("set_force", 6.0)  # runs at once
    (gone,) = new.superseded
    assert (gone.result, gone.reason, gone.request_id) == (
        qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_SUPERSEDED, 1)
    assert gone.text == "SET_FORCE #1 refused: superseded by SET_FORCE #2"
    assert g.due(NOW + 61) == []  # the superseded one never runs
    copy = g.receive(cmd(qdd.MAV_CMD_QDD_SET_FORCE, (8.0,), rid=1, expires_at=NOW + 120,
                         not_before=NOW + 60, confirmation=2), NOW + 31)
    assert ack_of(copy) == gone  # exactly once: a late copy gets the same answer
    assert g.counters.superseded == 1 and g.counters.refused.get("superseded") is None


def test_arming_and_disarming_are_one_kind_and_an_estop_cancels_every_waiting_one() -> None:
    g = gate()
    arm = g.receive(cmd(qdd.MAV_CMD_QDD_ARM, rid=1, not_before=NOW + 20), NOW)
    reset = g.receive(cmd(qdd.MAV_CMD_QDD_RESET_FAULT, rid=2, not_before=NOW + 20), NOW)
    assert ack_of(arm).result == ack_of(reset).result == qdd.MAV_RESULT_IN_PROGRESS
    disarm = g.receive(cmd(qdd.MAV_CMD_QDD_DISARM, rid=3, not_before=NOW + 25), NOW + 1)
    assert disarm is not None and [a.request_id for a in disarm.superseded] == [1]
    stop = g.receive(cmd(qdd.MAV_CMD_QDD_ESTOP, rid=4, expires_at=None), NOW + 2)
    assert stop is not None and stop.step == Step("estop")
    assert sorted(a.request_id for a in stop.superseded) == [2, 3]
    assert {a.text.rsplit(": ", 1)[1] for a in stop.superseded} == {
        "cancelled by an emergency stop"}
    assert g.due(NOW + 30) == []


def test_a_malformed_time_tag_or_one_past_the_expiry_is_refused() -> None:
    g = gate()
    late = ack_of(g.receive(cmd(qdd.MAV_CMD_QDD_RELEASE, rid=1, expires_at=NOW + 10,
                                not_before=NOW + 20), NOW))
    assert (late.result, late.reason) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_RANGE)
    assert "could never run" in late.text
    bad = cmd(qdd.MAV_CMD_QDD_RELEASE, rid=2)
    bad.param3, bad.param4 = 1.5, 0.0  # not a whole high part
    refused = ack_of(g.receive(bad, NOW))
    assert refused.reason == qdd.QDD_CMD_REASON_RANGE and "malformed" in refused.text
