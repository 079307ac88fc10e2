"""The operator client against a fake appliance side, over real zenoh sessions on loopback."""

from __future__ import annotations

import itertools
import math
import queue
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from pymavlink.dialects.v20 import common as stock_common

from qdd_appliance.errors import LinkError, SignatureError
from qdd_appliance.link import builders, frames, keys, texts
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.frames import SigningConfig
from qdd_appliance.link.station.devicelink import load_signing_key
from qdd_appliance.link.station.monitor import Received
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.link.station.requests import UnknownParam, command_params, float32
from qdd_appliance.link.station.view import Views

from .linkfake import FakeAppliance, Loopback, fake_appliance, loopback
from .waiting import WAIT_S, never, wait_for, wait_visible

KEY = bytes(range(32))
_names = itertools.count(1)


@pytest.fixture(scope="module")
def lb() -> Iterator[Loopback]:
    with loopback() as lb:
        yield lb


@pytest.fixture
def app(lb: Loopback) -> Iterator[FakeAppliance]:
    with fake_appliance(lb, f"dev{next(_names)}") as a:
        yield a


@pytest.fixture
def op(lb: Loopback) -> Iterator[Operator]:
    with Operator(lb.link(), name=f"op{next(_names)}") as o:
        yield o


def _collect(mon_get: object, want: set[str], timeout: float = WAIT_S) -> list[Received]:
    got: list[Received] = []
    deadline = time.monotonic() + timeout
    while not want <= {r.name for r in got}:
        assert time.monotonic() < deadline, f"saw only {sorted({r.name for r in got})}"
        r = mon_get(0.1)  # type: ignore[operator]
        if r is not None:
            got.append(r)
    return got


# -- commands ------------------------------------------------------------------

def test_a_command_is_acked_with_its_request_id_and_expiry(app: FakeAppliance,
                                                           op: Operator) -> None:
    t0 = time.time()
    res = op.send_command(app.device, "arm", expiry_s=10.0, timeout=2.0)
    assert res.accepted and res.outcome == "ACCEPTED" and res.attempts == 1
    assert 0 < res.rtt_s < 2.0 and not res.in_progress
    (sent,) = app.seen.commands
    assert sent.command == mav2.MAV_CMD_QDD_ARM and sent.confirmation == 0
    assert builders.decode_request_id(sent.param5) == res.request_id
    expiry = builders.decode_expiry(sent.param6, sent.param7)
    assert expiry is not None and t0 + 9.9 < expiry <= time.time() + 10.0
    assert (sent.get_srcSystem(), sent.get_srcComponent()) == (255, 190)
    assert app.seen.executed == [(mav2.MAV_CMD_QDD_ARM, res.request_id, 0.0)]


def test_lost_copies_are_resent_with_confirmation_and_the_same_expiry(
        app: FakeAppliance, op: Operator) -> None:
    op.send_command(app.device, "disarm", timeout=2.0)  # routes up; learns the target
    app.seen.commands.clear()
    app.drop_commands = 2
    res = op.send_command(app.device, "set-force", 7.5, timeout=0.2, retries=3)
    assert res.accepted and res.attempts == 3
    assert [c.confirmation for c in app.seen.commands] == [0, 1, 2]
    assert len({(c.param5, c.param6, c.param7) for c in app.seen.commands}) == 1
    assert app.seen.commands[-1].param1 == 7.5
    # the target was learned from the appliance's first reply
    assert (app.seen.commands[-1].target_system, app.seen.commands[-1].target_component) \
        == (1, 25)


def test_a_lost_ack_is_answered_again_and_not_executed_twice(app: FakeAppliance,
                                                              op: Operator) -> None:
    app.drop_acks = 1
    res = op.send_command(app.device, "release", timeout=0.3, retries=3)
    assert res.accepted and res.attempts == 2
    assert [e[0] for e in app.seen.executed] == [mav2.MAV_CMD_QDD_RELEASE]


def test_a_refusal_carries_its_reason_and_statustext(app: FakeAppliance,
                                                     op: Operator) -> None:
    res = op.send_command(app.device, "set-force", 50, timeout=2.0)
    assert res.result == mav2.MAV_RESULT_DENIED and not res.accepted
    assert res.reason == mav2.QDD_CMD_REASON_RANGE
    assert f"#{res.request_id}" in res.text and "above 20" in res.text
    assert "DENIED (RANGE)" in res.describe()
    assert app.seen.executed == []


def test_in_progress_keeps_waiting_for_the_final_ack(app: FakeAppliance,
                                                     op: Operator) -> None:
    res = op.send_command(app.device, "retract", timeout=1.0)
    assert res.accepted and res.in_progress and res.attempts == 1
    assert res.rtt_s >= 0.25


def test_silence_ends_in_no_ack_after_every_retry(app: FakeAppliance, op: Operator) -> None:
    app.mute = True
    t0 = time.monotonic()
    res = op.send_command(app.device, "arm", timeout=0.1, retries=2)
    assert res.result is None and res.outcome == "NO_ACK" and res.attempts == 3
    assert math.isnan(res.rtt_s) and time.monotonic() - t0 < 1.5
    assert len(app.seen.commands) == 3
    assert "no final ack after 3 attempts" in res.describe()


def test_a_stale_command_is_refused_as_expired(lb: Loopback, app: FakeAppliance) -> None:
    with Operator(lb.link(), name="late", clock=lambda: time.time() - 100.0) as late:
        res = late.send_command(app.device, "arm", expiry_s=10.0, timeout=2.0)
    assert res.result == mav2.MAV_RESULT_DENIED
    assert res.reason == mav2.QDD_CMD_REASON_EXPIRED and "expired" in res.text
    assert app.seen.executed == []


@pytest.mark.parametrize(("name", "value", "expect"), [
    ("arm", None, (mav2.MAV_CMD_QDD_ARM, [])),
    ("arm", "6", (mav2.MAV_CMD_QDD_ARM, [6.0])),
    ("set-force", 5, (mav2.MAV_CMD_QDD_SET_FORCE, [5.0])),
    ("set-zero", None, (mav2.MAV_CMD_QDD_SET_ZERO, [2.0])),
    ("set-zero", "force", (mav2.MAV_CMD_QDD_SET_ZERO, [1.0])),
    ("estop", None, (mav2.MAV_CMD_QDD_ESTOP, [])),
    ("reset", None, (mav2.MAV_CMD_QDD_RESET_FAULT, [])),
])
def test_command_params(name: str, value: object, expect: tuple[int, list[float]]) -> None:
    assert command_params(name, value) == expect  # type: ignore[arg-type]


@pytest.mark.parametrize(("name", "value"), [
    ("fly", None), ("set-force", None), ("set-force", "nan"), ("set-force", -1),
    ("set-force", "heavy"), ("set-zero", "both"), ("estop", "1")])
def test_bad_commands_are_refused_before_sending(name: str, value: object) -> None:
    with pytest.raises(LinkError):
        command_params(name, value)  # type: ignore[arg-type]


# -- presence and heartbeats ---------------------------------------------------

def test_presence_token_and_1hz_gcs_heartbeat(lb: Loopback, app: FakeAppliance) -> None:
    seen: queue.Queue[zenoh.Sample] = queue.Queue()
    sub = lb.session.liveliness().declare_subscriber(keys.operators_presence(), seen.put,
                                                     history=True)
    try:
        op = Operator(lb.link(), name="alice", heartbeat_period_s=0.1)
        put = seen.get(timeout=WAIT_S)
        assert (str(put.key_expr), put.kind) == ("qdd/operator/alice/presence",
                                                 zenoh.SampleKind.PUT)
        op.attach(app.device)
        wait_for(lambda: len(app.seen.heartbeats) >= 3, what="operator heartbeats")
        hb = app.seen.heartbeats[0]
        assert hb.type == mav2.MAV_TYPE_GCS and hb.autopilot == mav2.MAV_AUTOPILOT_INVALID
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (255, 190)
        op.close()
        gone = seen.get(timeout=WAIT_S)
        assert gone.kind == zenoh.SampleKind.DELETE
        n = len(app.seen.heartbeats)  # the beat stopped with the operator: 3 periods, none
        never(lambda: len(app.seen.heartbeats) > n, 0.3, "a heartbeat after the close")
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]


def test_a_passive_operator_neither_beats_nor_shows(lb: Loopback, app: FakeAppliance) -> None:
    seen: queue.Queue[zenoh.Sample] = queue.Queue()
    sub = lb.session.liveliness().declare_subscriber("qdd/operator/quiet/presence", seen.put,
                                                     history=True)
    try:
        with Operator(lb.link(), name="quiet", passive=True,
                      heartbeat_period_s=0.05) as op:
            op.attach(app.device)
            assert op.wait_for(app.device, WAIT_S), "the appliance's cmd subscriber is not seen"
            never(lambda: app.seen.heartbeats, 0.4, "a heartbeat of its own (8 periods)")
            assert op.send_heartbeats() == 1  # by hand, it still can
            wait_for(lambda: len(app.seen.heartbeats) == 1, what="one heartbeat")
            never(lambda: len(app.seen.heartbeats) > 1 or not seen.empty(), 0.2,
                  "a second heartbeat or its presence")
        assert len(app.seen.heartbeats) == 1 and seen.empty()
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]


# -- monitoring ----------------------------------------------------------------

def test_monitor_decodes_telemetry_like_stock_pymavlink(lb: Loopback, app: FakeAppliance,
                                                        op: Operator) -> None:
    raw: queue.Queue[bytes] = queue.Queue()
    sub = op.session.declare_subscriber(app.keys.telemetry("HEARTBEAT"),
                                        lambda s: raw.put(s.payload.to_bytes()))
    with op.monitor([app.device]) as mon:
        # the monitor's telemetry subscription reaches the appliance (raw's covers only
        # HEARTBEAT: the probe's key is one the monitor alone takes)
        wait_visible(lb.session, app.keys.telemetry("QDD_PROBE_STATE"),
                     what="the monitor's telemetry subscriber")
        app.state = mav2.QDD_STATE_IN_CONTACT
        app.publish_status(force=5.1, setpoint=5.0)
        got = _collect(mon.get, {"HEARTBEAT", "QDD_PROBE_STATE"})
    sub.undeclare()  # type: ignore[no-untyped-call]
    by = {r.name: r for r in got}
    hb = by["HEARTBEAT"]
    assert (hb.device, hb.kind, hb.key) == (app.device, "telemetry",
                                            f"qdd/{app.device}/telemetry/HEARTBEAT")
    assert isinstance(hb.msg, mav2.MAVLink_heartbeat_message)
    assert hb.msg.custom_mode == mav2.QDD_STATE_IN_CONTACT
    assert hb.msg.system_status == mav2.MAV_STATE_ACTIVE
    assert hb.msg.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED
    probe = by["QDD_PROBE_STATE"].msg
    assert isinstance(probe, mav2.MAVLink_qdd_probe_state_message)
    assert probe.force == pytest.approx(5.1) and probe.state == mav2.QDD_STATE_IN_CONTACT
    # the same bytes through stock pymavlink's common dialect
    stock = stock_common.MAVLink(None).parse_buffer(raw.get(timeout=WAIT_S))
    assert stock is not None and stock[0].get_type() == "HEARTBEAT"
    assert stock[0].custom_mode == mav2.QDD_STATE_IN_CONTACT
    views = Views()
    for r in got:
        views.update(r)
    view = views.devices[app.device]
    assert view.complete and view.armed and view.force_n == pytest.approx(5.1)
    assert "IN_CONTACT" in view.line() and view.as_json()["state"] == "IN_CONTACT"


def test_a_late_monitor_gets_the_event_history(app: FakeAppliance, op: Operator) -> None:
    app.event("armed", mav2.QDD_STATE_ARMED)
    app.event("contact at 0.6 N", mav2.QDD_STATE_IN_CONTACT)
    app.wait_published()  # put through zenoh: in the cache, and no subscriber heard them
    with op.monitor([app.device]) as mon:  # joins after both events were published
        events: list[Received] = []
        deadline = time.monotonic() + WAIT_S
        while len(events) < 2:
            assert time.monotonic() < deadline, "no event history"
            r = mon.get(0.1)
            if r is not None and r.name == "QDD_EVENT":
                events.append(r)
    assert [e.msg.seq for e in events] == [1, 2]  # type: ignore[attr-defined]
    assert events[1].kind == "events" and texts.text_of(events[1].msg) == "contact at 0.6 N"
    views = Views()
    for e in events:
        views.update(e)
    assert views.devices[app.device].last_event == "#2 contact at 0.6 N"


def test_a_wildcard_monitor_sees_every_device(lb: Loopback, op: Operator) -> None:
    with fake_appliance(lb, "ward-a") as a, fake_appliance(lb, "ward-b") as b, \
            op.monitor() as mon:
        wait_visible(lb.session, a.keys.telemetry("HEARTBEAT"), what="the wildcard monitor")
        seen: set[str] = set()
        deadline = time.monotonic() + WAIT_S
        while seen != {"ward-a", "ward-b"}:
            assert time.monotonic() < deadline, f"saw {seen}"
            a.publish_status()
            b.publish_status()
            r = mon.get(0.1)
            if r is not None and r.name == "HEARTBEAT":
                seen.add(r.device)
        assert mon.stats().frames >= 2 and mon.stats().rejected == 0


# -- parameters ----------------------------------------------------------------

def test_param_list_asks_again_for_missing_indices(app: FakeAppliance, op: Operator) -> None:
    app.drop_list_indices = {1, 3}
    values = op.param_list(app.device, timeout=0.3)
    assert [p.name for p in values] == ["CTL_FORCE", "CTL_KP", "CTL_KI", "SAF_FORCE_LIM"]
    assert [p.index for p in values] == [0, 1, 2, 3] and {p.count for p in values} == {4}
    assert values[1].value == float32(0.02) and values[1].type == mav2.MAV_PARAM_TYPE_REAL32
    reads = [m.param_index for m in app.seen.others
             if isinstance(m, mav2.MAVLink_param_request_read_message)]
    assert sorted(reads) == [1, 3]


def test_param_get_and_set_and_a_refused_set(app: FakeAppliance, op: Operator) -> None:
    assert op.param_get(app.device, "CTL_KP").value == float32(0.02)
    ok = op.param_set(app.device, "CTL_KP", 0.05)
    assert ok.accepted and ok.value == float32(0.05) and ok.attempts == 1
    assert app.params["CTL_KP"].value == float32(0.05)
    refused = op.param_set(app.device, "SAF_FORCE_LIM", 50.0)
    assert not refused.accepted and refused.value == 12.0
    assert "refused" in refused.text and "[1, 20]" in refused.text
    assert app.params["SAF_FORCE_LIM"].value == 12.0


def test_an_unknown_param_is_refused_with_the_reason(app: FakeAppliance,
                                                     op: Operator) -> None:
    with pytest.raises(UnknownParam, match="unknown parameter 'NOPE'"):
        op.param_get(app.device, "NOPE", timeout=0.2, retries=1)
    with pytest.raises(LinkError, match=r"1\.\.16"):
        op.param_get(app.device, "A_NAME_LONGER_THAN_16", timeout=0.1)


# -- signing -------------------------------------------------------------------

def test_signed_commands_pass_and_unsigned_ones_are_refused(lb: Loopback) -> None:
    with fake_appliance(lb, "signed", signing=SigningConfig(KEY)) as app:
        with Operator(lb.link(), name="keyed", signing=SigningConfig(KEY, link_id=7)) as op:
            assert op.send_command(app.device, "arm", timeout=2.0).accepted
            assert op.param_get(app.device, "CTL_FORCE").value == 5.0
        with Operator(lb.link(), name="keyless", passive=True) as op:
            res = op.send_command(app.device, "disarm", timeout=0.2, retries=1)
        assert res.result is None
        assert app._rx.counters.unsigned == 2
        assert [e[0] for e in app.seen.executed] == [mav2.MAV_CMD_QDD_ARM]


def test_signing_key_files(tmp_path: Path) -> None:
    raw, hexed, bad = tmp_path / "raw.key", tmp_path / "hex.key", tmp_path / "bad.key"
    raw.write_bytes(KEY)
    hexed.write_text(KEY.hex() + "\n")
    bad.write_text("abc")
    assert load_signing_key(raw).secret_key == KEY
    assert load_signing_key(hexed, link_id=3) == SigningConfig(KEY, link_id=3)
    with pytest.raises(SignatureError, match="32 bytes or 64 hex"):
        load_signing_key(bad)
    with pytest.raises(SignatureError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")


def test_the_view_shows_a_long_event_text_whole() -> None:
    text = "operator link lost: no operator heartbeat for 5.2 s, and more words after it"
    tx, rx = frames.MavCodec(1, 25), frames.MavCodec(255, 190)
    views = Views()
    for chunk in texts.statustext_chunks(4, text, chunk_id=3):
        (msg,) = rx.parse(tx.pack(chunk))
        view = views.update(Received("bed-2", "events", "qdd/bed-2/events", msg, 0.0))
    assert view.last_event == text
