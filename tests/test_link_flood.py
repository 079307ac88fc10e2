"""The link under hostile inbound traffic (issue 15), on loopback with a real appliance.

- an oversized payload on ``cmd`` is dropped before any work (it never reaches the
  parser), and the link keeps answering;
- link loss is detected by a thread that no inbound traffic can starve: with the
  parser stuck, or under a flood of 1 MB payloads of concatenated heartbeats, an
  operator that leaves is lost and the appliance releases;
- a liveliness token is not an operator: only a token whose own (signed) heartbeats
  arrive counts, so bare tokens neither make the link ok nor keep it ok.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from qdd_appliance.link import keys
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import MavCodec
from qdd_appliance.link.session import LinkConfig, open_session
from qdd_appliance.safety.states import State

from .servicehelp import (
    Operator,
    RigFactory,
    make_rig_fixture,  # noqa: F401 (the make_rig fixture)
)

MB = 1 << 20
WAIT_S = 10.0


@pytest.fixture
def rigs(request: pytest.FixtureRequest) -> RigFactory:
    factory: RigFactory = request.getfixturevalue("make_rig")
    return factory


def _heartbeats_mb() -> bytes:
    """1 MB of valid, unsigned HEARTBEAT frames back to back (an attacker's)."""
    codec = MavCodec(254, 1)
    hb = qdd.MAVLink_heartbeat_message(qdd.MAV_TYPE_GCS, qdd.MAV_AUTOPILOT_INVALID, 0, 0,
                                       qdd.MAV_STATE_ACTIVE, 3)
    frame = codec.pack(hb)
    return frame * (MB // len(frame))


@contextlib.contextmanager
def _flood(endpoint: str, device: str, payload: bytes) -> Iterator[threading.Event]:
    """An attacker's own session puts ``payload`` on the device's cmd key over and over
    (every 50 ms) until the end; yields an event set once the first one went out."""
    stop, first = threading.Event(), threading.Event()
    session = open_session(LinkConfig(connect=(endpoint,)))
    pub = session.declare_publisher(keys.device_keys(device).cmd)

    def run() -> None:
        while not stop.is_set():
            pub.put(payload)
            first.set()
            stop.wait(0.05)

    t = threading.Thread(target=run, daemon=True, name="test-flood")
    t.start()
    try:
        yield first
    finally:
        stop.set()
        t.join(WAIT_S)
        pub.undeclare()
        session.close()  # type: ignore[no-untyped-call]


def _arm_into_contact(rig: Any, rid: int) -> None:
    op = rig.operator
    mark = op.send(qdd.MAV_CMD_QDD_ARM, rid=rid)
    assert op.ack(qdd.MAV_CMD_QDD_ARM, rid, start=mark).result == qdd.MAV_RESULT_ACCEPTED
    rig.wait_state(State.IN_CONTACT)


def test_an_oversized_payload_never_reaches_the_parser(rigs: RigFactory) -> None:
    rig = rigs()
    op = rig.operator
    op.pub.put(b"\xfd" * MB)
    mark = op.send(qdd.MAV_CMD_QDD_ESTOP, rid=61, expires_in=None)
    assert op.ack(qdd.MAV_CMD_QDD_ESTOP, 61, start=mark).result == qdd.MAV_RESULT_ACCEPTED
    s = rig.service.stats()
    assert s.oversized == 1
    # not one byte of it was scanned: the parser saw only the operator's frames
    assert (s.codec.garbage_bytes, s.codec.bad_flags, s.codec.truncated) == (0, 0, 0)


def test_link_loss_is_detected_while_the_parser_is_stuck(rigs: RigFactory,
                                                         monkeypatch: Any) -> None:
    rig = rigs()
    op = rig.operator
    _arm_into_contact(rig, 62)
    entered, release = threading.Event(), threading.Event()
    parse = rig.service.codec.parse

    def stuck(data: bytes, **kw: Any) -> list[Any]:
        entered.set()
        release.wait(WAIT_S * 3)
        return parse(data, **kw)

    monkeypatch.setattr(rig.service.codec, "parse", stuck)
    try:
        op.send(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=63)
        assert entered.wait(WAIT_S)
        op.beating.clear()
        op.leave()  # the operator dies while the service thread is busy
        rig.wait_link(False, timeout=WAIT_S)
        rig.wait_state(State.STANDBY)  # policy release: ramped down to zero
        assert rig.app.motor.last_command_current_a == 0.0
    finally:
        release.set()


def test_a_flood_of_heartbeat_megabytes_starves_nothing(rigs: RigFactory) -> None:
    rig = rigs()
    op = rig.operator
    _arm_into_contact(rig, 64)
    with _flood(rig.service.link.listen[0], rig.service.link.device,
                _heartbeats_mb()) as first:
        assert first.wait(WAIT_S)
        mark = op.mark()
        op.heartbeat(lambda m: True, start=mark)  # telemetry still flows
        mark = op.send(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=65)
        assert op.ack(qdd.MAV_CMD_QDD_SET_FORCE, 65, start=mark).result == \
            qdd.MAV_RESULT_ACCEPTED
        op.beating.clear()
        op.leave()
        rig.wait_link(False, timeout=WAIT_S)
        rig.wait_state(State.STANDBY)
    s = rig.service.stats()
    assert s.oversized >= 1 and s.codec.garbage_bytes == 0


def _bare_tokens(endpoint: str, n: int) -> tuple[zenoh.Session, list[zenoh.LivelinessToken]]:
    session = open_session(LinkConfig(connect=(endpoint,)))
    tokens = [session.liveliness().declare_token(keys.operator_presence(f"bare-{i}"))
              for i in range(n)]
    return session, tokens


def test_bare_liveliness_tokens_are_not_operators(rigs: RigFactory) -> None:
    rig = rigs(operator=False, require_operator=True)
    endpoint = rig.service.link.listen[0]
    session, tokens = _bare_tokens(endpoint, 100)
    try:
        real = Operator(endpoint, rig.service.link.device, name="real")
        rig.op = real
        rig.wait_link(True)  # the real one beats, signed: it counts
        s = rig.service.stats()
        assert s.operators == (keys.operator_presence("real"),)
        assert s.tokens >= 1
        mark = real.mark()
        real.beating.clear()
        real.leave()
        rig.wait_link(False)
        real.text("operator link lost: no operator present", start=mark,
                  key=real.keys.events)
        assert rig.service.stats().operators == ()
    finally:
        for t in tokens:
            t.undeclare()
        session.close()  # type: ignore[no-untyped-call]


def test_a_token_with_unsigned_heartbeats_is_not_an_operator(rigs: RigFactory) -> None:
    rig = rigs(operator=False, require_operator=True)
    endpoint = rig.service.link.listen[0]
    fake = Operator(endpoint, rig.service.link.device, name="forger")
    fake.codec = MavCodec(255, 190)  # no key: its heartbeats are refused
    try:
        real = Operator(endpoint, rig.service.link.device, name="real")
        rig.op = real
        rig.wait_link(True)
        assert rig.service.stats().operators == (keys.operator_presence("real"),)
        assert rig.service.stats().codec.unsigned >= 1
    finally:
        fake.close()
