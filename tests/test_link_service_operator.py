"""The link service end to end with an operator: heartbeats, commands, link loss, the end.

The rig (the appliance paced on a thread, the operator's zenoh session) is in
tests/servicehelp.py.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as stock

from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import MavCodec, SigningConfig
from qdd_appliance.safety.states import State

from .servicehelp import (
    US,
    RigFactory,
    _ft300_streaming,
    make_rig_fixture,  # noqa: F401 (make_rig_fixture: the make_rig fixture)
)
from .waiting import never, wait_for


def test_heartbeat_goes_standby_to_active_as_it_arms_and_makes_contact(
        make_rig: RigFactory) -> None:
    rig = make_rig()
    op = rig.operator
    standby = op.heartbeat(lambda m: m.custom_mode == qdd.QDD_STATE_STANDBY)
    assert standby.system_status == qdd.MAV_STATE_STANDBY == 3
    assert not standby.base_mode & qdd.MAV_MODE_FLAG_SAFETY_ARMED
    assert (standby.get_srcSystem(), standby.get_srcComponent()) == US
    assert standby.get_signed()
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=1)
    assert op.ack(qdd.MAV_CMD_QDD_ARM, 1, start=mark).result == qdd.MAV_RESULT_ACCEPTED
    contact = op.heartbeat(lambda m: m.custom_mode == qdd.QDD_STATE_IN_CONTACT, start=mark)
    assert contact.system_status == qdd.MAV_STATE_ACTIVE == 4
    assert contact.base_mode & qdd.MAV_MODE_FLAG_SAFETY_ARMED
    # stock pymavlink's common dialect reads the same frame
    raw = contact.get_msgbuf()
    (again,) = stock.MAVLink(None).parse_buffer(bytes(raw)) or []
    assert (again.system_status, again.custom_mode) == (4, 3)
    # the probe state and the contact event came too
    probe = op.wait_for(lambda k, m: m.get_type() == "QDD_PROBE_STATE"
                        and m.state == qdd.QDD_STATE_IN_CONTACT, start=mark)
    assert probe.force > 0.3 and probe.force_setpoint == rig.app.setpoint_n
    assert math.isfinite(probe.force_std) and probe.loop_rate > 900
    ev = op.wait_for(lambda k, m: k == op.keys.events and m.get_type() == "QDD_EVENT"
                     and m.to_state == qdd.QDD_STATE_IN_CONTACT, start=mark)
    assert ev.cause == qdd.QDD_EVENT_CAUSE_CONTACT and ev.from_state == qdd.QDD_STATE_ARMED
    op.text("ARMED->IN_CONTACT: contact", start=mark, key=op.keys.events)
    for kind in ("SYS_STATUS", "QDD_LOOP_STATS", "QDD_HIGH_LATENCY"):
        op.wait_for(lambda k, m, kind=kind: m.get_type() == kind, what=kind)
    s = rig.service.stats()
    assert s.samples_dropped == 0 and s.events_dropped == 0 and not s.unsent


def test_arm_set_force_estop_reset_round_trip(make_rig: RigFactory) -> None:
    rig = make_rig()
    op, app = rig.operator, rig.app
    mark = op.send(qdd.MAV_CMD_QDD_ARM, (4.0,), rid=10)
    assert op.ack(qdd.MAV_CMD_QDD_ARM, 10, start=mark).result == qdd.MAV_RESULT_ACCEPTED
    assert app.setpoint_n == 4.0 and app.state in (State.ARMED, State.IN_CONTACT)
    mark = op.send(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=11)
    assert op.ack(qdd.MAV_CMD_QDD_SET_FORCE, 11, start=mark).result == \
        qdd.MAV_RESULT_ACCEPTED
    assert app.setpoint_n == 6.0
    mark = op.send(qdd.MAV_CMD_QDD_SET_FORCE, (19.0,), rid=12)
    no = op.ack(qdd.MAV_CMD_QDD_SET_FORCE, 12, start=mark)
    assert (no.result, no.progress) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_RANGE)
    op.text("SET_FORCE #12 refused: force setpoint 19 N above", start=mark, key=op.keys.ack)
    mark = op.send(qdd.MAV_CMD_QDD_ESTOP, rid=13, expires_in=None)  # needs no expiry
    assert op.ack(qdd.MAV_CMD_QDD_ESTOP, 13, start=mark).result == qdd.MAV_RESULT_ACCEPTED
    assert app.state is State.FAULT
    op.heartbeat(lambda m: m.system_status == qdd.MAV_STATE_EMERGENCY, start=mark)
    mark = op.send(qdd.MAV_CMD_QDD_RESET_FAULT, rid=14)
    assert op.ack(qdd.MAV_CMD_QDD_RESET_FAULT, 14, start=mark).result == \
        qdd.MAV_RESULT_ACCEPTED
    assert app.state is State.STANDBY
    mark = op.send(qdd.MAV_CMD_QDD_RESET_FAULT, rid=15)  # not in FAULT any more
    no = op.ack(qdd.MAV_CMD_QDD_RESET_FAULT, 15, start=mark)
    assert (no.result, no.progress) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_STATE)
    mark = op.send(12345, rid=16)
    assert op.ack(12345, 16, start=mark).result == qdd.MAV_RESULT_UNSUPPORTED


def test_a_duplicate_is_acked_twice_and_executed_once(make_rig: RigFactory) -> None:
    rig = make_rig()
    op = rig.operator
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=21)
    first = op.ack(qdd.MAV_CMD_QDD_ARM, 21, start=mark)
    rig.wait_state(State.IN_CONTACT)
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=21, confirmation=1)  # a retry
    second = op.ack(qdd.MAV_CMD_QDD_ARM, 21, start=mark)
    assert first.result == second.result == qdd.MAV_RESULT_ACCEPTED
    # stock COMPONENT_ARM_DISARM with the same id is a different command: it runs
    mark = op.send(qdd.MAV_CMD_COMPONENT_ARM_DISARM, (1,), rid=21)
    third = op.ack(qdd.MAV_CMD_COMPONENT_ARM_DISARM, 21, start=mark)
    assert third.result == qdd.MAV_RESULT_DENIED  # arm needs STANDBY: it did run
    armed = [e for e in rig.app.machine.events if e.to_state is State.ARMED]
    assert len(armed) == 1
    g = rig.service.stats().gate
    assert (g.executed, g.reacked) == (2, 1)


def test_an_expired_command_is_refused(make_rig: RigFactory) -> None:
    rig = make_rig()
    op = rig.operator
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=31, expires_in=-3.0)
    no = op.ack(qdd.MAV_CMD_QDD_ARM, 31, start=mark)
    assert (no.result, no.progress) == (qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_EXPIRED)
    op.text("ARM #31 refused: expired", start=mark, key=op.keys.ack)
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=32, expires_in=None)
    no = op.ack(qdd.MAV_CMD_QDD_ARM, 32, start=mark)
    assert no.progress == qdd.QDD_CMD_REASON_NO_EXPIRY
    never(lambda: rig.app.state in (State.ARMED, State.IN_CONTACT), 0.2,
          "a refused arm armed the appliance")
    assert rig.app.state is State.STANDBY
    assert rig.service.stats().gate.refused == {"expired": 1, "no_expiry": 1}


def test_unsigned_and_badly_signed_commands_are_refused_and_counted(
        make_rig: RigFactory) -> None:
    rig = make_rig()
    op = rig.operator
    unsigned = MavCodec(255, 190)
    forger = MavCodec(255, 191, signing=SigningConfig(bytes(32)), clock=time.time)
    mark = op.send(qdd.MAV_CMD_QDD_ESTOP, rid=41, codec=unsigned)
    op.send(qdd.MAV_CMD_QDD_ESTOP, rid=42, codec=forger)
    with pytest.raises(AssertionError, match="timed out"):
        op.wait_for(lambda k, m: m.get_type() == "COMMAND_ACK", start=mark, timeout=1.0)
    codec = rig.service.stats().codec
    assert codec.unsigned >= 1 and codec.bad_signature >= 1
    assert rig.app.state is State.STANDBY
    mark = op.send(qdd.MAV_CMD_QDD_ESTOP, rid=43)  # the signed one is executed
    assert op.ack(qdd.MAV_CMD_QDD_ESTOP, 43, start=mark).result == qdd.MAV_RESULT_ACCEPTED


def test_operator_leaving_loses_the_link_and_the_appliance_releases(
        make_rig: RigFactory) -> None:
    rig = make_rig()
    op = rig.operator
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=51)
    op.ack(qdd.MAV_CMD_QDD_ARM, 51, start=mark)
    rig.wait_state(State.IN_CONTACT)
    mark = op.mark()
    op.leave()
    rig.wait_link(False, timeout=5.0)
    rig.wait_state(State.STANDBY)  # policy "release": ramp down, then STANDBY
    assert any(e.cause == "operator link lost: release" for e in rig.app.machine.events)
    assert rig.app.motor.last_command_current_a == 0.0
    kinds = [e.to_state for e in rig.app.machine.events]
    assert kinds[-2:] == [State.RELEASING, State.STANDBY]
    assert rig.service.stats().link_losses == 1
    op.present()
    rig.wait_link(True, timeout=5.0)
    # its session stayed subscribed: it saw both on the events key
    op.text("operator link lost: no operator present", start=mark, key=op.keys.events)
    op.text("operator link back", start=mark, key=op.keys.events)


def test_silent_operator_times_out(make_rig: RigFactory) -> None:
    rig = make_rig(operator_timeout_s=1.0)
    op = rig.operator
    mark = op.mark()
    op.beating.clear()  # still present, but no heartbeats
    rig.wait_link(False, timeout=5.0)
    op.text("operator link lost: no operator heartbeat for 1.", start=mark,
            key=op.keys.events)
    op.beating.set()
    rig.wait_link(True, timeout=5.0)
    assert rig.service.stats().link_losses == 1


def test_without_operators_the_link_counts_as_ok_unless_required(
        make_rig: RigFactory) -> None:
    lax = make_rig(operator=False)
    strict = make_rig(operator=False, require_operator=True)
    for rig in (lax, strict):  # both booted, and the FT300 streaming (fused arms on it)
        rig.wait_state(State.STANDBY)
        wait_for(functools.partial(_ft300_streaming, rig), what="an FT300 sample")
    assert lax.app.link_ok and lax.service.stats().link_ok
    assert not strict.app.link_ok
    verdicts: dict[str, list[Any]] = {"lax": [], "strict": []}
    answered = {name: threading.Event() for name in verdicts}

    def reply(name: str) -> Callable[[Any], None]:
        def got(v: Any) -> None:
            verdicts[name].append(v)
            answered[name].set()
        return got

    lax.app.submit("arm", reply=reply("lax"))
    strict.app.submit("arm", reply=reply("strict"))
    lax.wait_state(State.ARMED)
    strict.wait_state(State.STANDBY)
    for name, done in answered.items():  # each loop answers on its own thread, in its time
        assert done.wait(5.0), f"no verdict from {name}"
    assert [(v.accepted, v.reason) for v in verdicts["lax"]] == [(True, "")]
    assert [(v.accepted, v.reason) for v in verdicts["strict"]] == [
        (False, "no operator on the link")]
    assert all(e.to_state is not State.ARMED for e in strict.app.machine.events)


def test_the_last_state_is_published_before_the_session_closes(
        make_rig: RigFactory) -> None:
    """A listener's last HEARTBEAT is the state the appliance ended in (issue 16: it used
    to be the last periodic beat's, ACTIVE, although the appliance had stopped)."""
    rig = make_rig(status_rate_hz=0.2)  # a beat to start with, the next 5 s later
    op = rig.operator
    assert rig.app.state is State.STANDBY
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=1)
    assert op.ack(qdd.MAV_CMD_QDD_ARM, 1, start=mark).result == qdd.MAV_RESULT_ACCEPTED
    mark = op.send(qdd.MAV_CMD_QDD_ESTOP, rid=2)
    op.ack(qdd.MAV_CMD_QDD_ESTOP, 2, start=mark)
    rig.wait_state(State.FAULT)
    rig.running.end()
    rig.service.close()
    last = op.heartbeat(lambda m: m.custom_mode == qdd.QDD_STATE_FAULT, start=mark)
    assert last.system_status in (qdd.MAV_STATE_CRITICAL, qdd.MAV_STATE_EMERGENCY)
    beats = op.on_key(op.keys.telemetry("HEARTBEAT"))  # the device's, not the operator's
    assert beats[-1].custom_mode == qdd.QDD_STATE_FAULT
