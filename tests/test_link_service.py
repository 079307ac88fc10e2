"""The link service end to end on loopback, with a real appliance on the virtual plant.

The appliance runs in lockstep on a thread, paced to ``SPEED`` simulated seconds per
wall second (so zenoh's threads and the service thread get the CPU, and nothing
depends on this 2-core machine keeping a real-time 1 kHz loop). The operator is a
separate zenoh session that connects to the service's loopback listener (multicast
scouting off), holds a liveliness token, sends signed heartbeats and commands, and
decodes everything it receives with pymavlink (the generated dialect, and stock
``common`` for HEARTBEAT), one parser per key: zenoh's priorities may reorder frames
across keys, and a signing-aware parser refuses a stream's older timestamps.
"""

from __future__ import annotations

import functools
import math
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh
from pymavlink.dialects.v20 import common as stock

from qdd_appliance.appliance.core import Appliance
from qdd_appliance.errors import ConfigError
from qdd_appliance.link import keys
from qdd_appliance.link.builders import command_long
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import MavCodec, SigningConfig, device_key
from qdd_appliance.link.outbox import qos_for_key
from qdd_appliance.link.service import LinkService, LinkServiceConfig
from qdd_appliance.link.session import LinkConfig, open_session
from qdd_appliance.safety.states import State

from .delayproxy import free_port
from .linkrig import Running, make_appliance, run_paced
from .waiting import never, wait_for, wait_matching

KEY = bytes(range(32))
WAIT_S = 10.0
US = (1, 25)


# -- the appliance on a thread: tests/linkrig.py (make_appliance, run_paced) --------


# -- the operator -------------------------------------------------------------------------

Msg = Any  # a pymavlink message


@dataclass(frozen=True)
class Text:
    """A whole STATUSTEXT, its chunks (MAVLink 2 ``id`` / ``chunk_seq``) joined."""

    severity: int
    text: str

    def get_type(self) -> str:
        return "TEXT"


class Operator:
    """A far end in its own zenoh session: presence, heartbeats, commands, a decoder."""

    def __init__(self, endpoint: str, device: str, *, name: str = "tester",
                 signed: bool = True) -> None:
        self.signed = signed  # the appliance signs what it sends: check its signatures
        self.keys = keys.device_keys(device)
        self.session = open_session(LinkConfig(connect=(endpoint,)))
        self.key = device_key(KEY, device, US[0])  # the device's own signing key
        self.codec = MavCodec(255, 190, signing=SigningConfig(self.key, link_id=1),
                              clock=time.time)
        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self.got: list[tuple[str, Msg]] = []
        self._parsers: dict[str, Any] = {}
        self._chunks: dict[tuple[str, int], list[str]] = {}
        self.sub = self.session.declare_subscriber(f"{self.keys.prefix}/**", self._on)
        # the real operator's quality of service on cmd (reliable, BLOCK): with zenoh's
        # default (DROP) a command queued behind a large payload was dropped under load
        q = qos_for_key(self.keys.cmd)
        self.pub = self.session.declare_publisher(
            self.keys.cmd, congestion_control=q.congestion_control, priority=q.priority,
            express=q.express)
        self.name = name
        self.token: zenoh.LivelinessToken | None = None
        self.present()
        self.beating = threading.Event()
        self.beating.set()
        self._closing = threading.Event()
        self._beat = threading.Thread(target=self._beats, daemon=True)
        self._beat.start()

    def present(self) -> None:
        self.token = self.session.liveliness().declare_token(keys.operator_presence(self.name))

    def leave(self) -> None:
        assert self.token is not None
        self.token.undeclare()
        self.token = None

    def close(self) -> None:
        self._closing.set()
        self._beat.join(2.0)
        self.sub.undeclare()
        self.pub.undeclare()
        if self.token is not None:
            self.token.undeclare()
        self.session.close()

    def _on(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._cond:
            parser = self._parsers.get(key)
            if parser is None:
                parser = self._parsers[key] = qdd.MAVLink(None)
                if self.signed:
                    parser.signing.secret_key = self.key  # pymavlink checks signatures
                parser.robust_parsing = True
            for m in parser.parse_buffer(sample.payload.to_bytes()) or []:
                if m.get_type() != "BAD_DATA":
                    self.got.append((key, m))
                if m.get_type() == "STATUSTEXT":
                    self._join(key, m)
            self._cond.notify_all()

    def _join(self, key: str, m: Msg) -> None:
        if m.id == 0:
            self.got.append((key, Text(m.severity, m.text)))
            return
        parts = self._chunks.setdefault((key, m.id), [])
        parts.append(m.text)
        if len(m.text) < 50:
            self.got.append((key, Text(m.severity, "".join(parts))))
            del self._chunks[(key, m.id)]

    def _beats(self) -> None:
        hb = qdd.MAVLink_heartbeat_message(qdd.MAV_TYPE_GCS, qdd.MAV_AUTOPILOT_INVALID, 0, 0,
                                           qdd.MAV_STATE_ACTIVE, 3)
        while not self._closing.wait(0.25):
            if self.beating.is_set():
                self.put(hb)

    def put(self, msg: Msg, codec: MavCodec | None = None) -> None:
        # packed and put under one lock: were the heartbeat thread to put a frame
        # signed later than ours before ours, the service would refuse ours as a replay
        with self._lock:  # the attachment names us: it ties our heartbeats to our token
            self.pub.put((codec or self.codec).pack(msg), attachment=self.name.encode())

    def send(self, command: int, params: Sequence[float] = (), *, rid: int,
             expires_in: float | None = 10.0, confirmation: int = 0,
             codec: MavCodec | None = None) -> int:
        """Send a command; returns the mark to wait for its answers from."""
        mark = self.mark()
        expires = None if expires_in is None else time.time() + expires_in
        self.put(command_long(command, target_system=US[0], target_component=US[1],
                              expires_at=expires, request_id=rid, params=params,
                              confirmation=confirmation), codec)
        return mark

    def mark(self) -> int:
        with self._cond:
            return len(self.got)

    def wait_for(self, pred: Callable[[str, Msg], bool], *, start: int = 0,
                 timeout: float = WAIT_S, what: str = "") -> Msg:
        deadline = time.monotonic() + timeout
        with self._cond:
            i = start
            while True:
                for key, m in self.got[i:]:
                    if pred(key, m):
                        return m
                i = len(self.got)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AssertionError(f"timed out waiting for {what or pred}")
                self._cond.wait(remaining)

    def ack(self, command: int, rid: int, *, start: int, timeout: float = WAIT_S) -> Msg:
        return self.wait_for(
            lambda k, m: k == self.keys.ack and m.get_type() == "COMMAND_ACK"
            and m.command == command and m.result_param2 == rid,
            start=start, timeout=timeout, what=f"COMMAND_ACK {command} #{rid}")

    def text(self, needle: str, *, start: int, key: str | None = None) -> Msg:
        return self.wait_for(
            lambda k, m: m.get_type() == "TEXT" and needle in m.text
            and (key is None or k == key), start=start, what=f"STATUSTEXT {needle!r}")

    def heartbeat(self, pred: Callable[[Msg], bool], *, start: int = 0,
                  timeout: float = WAIT_S) -> Msg:
        return self.wait_for(lambda k, m: k == self.keys.telemetry("HEARTBEAT")
                             and pred(m), start=start, timeout=timeout, what="HEARTBEAT")

    def messages(self, kind: str) -> list[Msg]:
        with self._cond:
            return [m for _, m in self.got if m.get_type() == kind]

    def on_key(self, key: str) -> list[Msg]:
        with self._cond:
            return [m for k, m in self.got if k == key]


# -- the rig --------------------------------------------------------------------------------

@dataclass
class Rig:
    app: Appliance
    service: LinkService
    running: Running
    op: Operator | None
    params_path: Path

    @property
    def operator(self) -> Operator:
        assert self.op is not None
        return self.op

    def wait_state(self, state: State, timeout: float = WAIT_S) -> None:
        wait_for(lambda: self.app.state is state, timeout,
                 lambda: f"{state.name} (still {self.app.state.name})")

    def wait_link(self, ok: bool, timeout: float = WAIT_S) -> None:
        wait_for(lambda: self.app.link_ok is ok, timeout,
                 lambda: f"link_ok {ok} (still {self.app.link_ok})")


RigFactory = Callable[..., Rig]


@pytest.fixture
def make_rig(tmp_path: Path) -> Iterator[RigFactory]:
    made: list[Rig] = []

    def make(operator: bool = True, device: str | None = None, **changes: Any) -> Rig:
        device = device or f"t{uuid.uuid4().hex[:12]}"
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        params_path = tmp_path / f"{device}.toml"
        cfg = LinkServiceConfig(**{
            "signing_key": KEY.hex(), "status_rate_hz": 4.0, "high_latency_period_s": 1.0,
            "params_path": str(params_path), **changes})
        app, _clock, buses = make_appliance()
        service = LinkService(LinkConfig(device=device, listen=(endpoint,)), cfg)
        service.attach(app)
        running = run_paced(app, buses, service.on_tick)
        op = Operator(endpoint, device, signed=cfg.signing_key is not None) \
            if operator else None
        rig = Rig(app, service, running, op, params_path)
        made.append(rig)
        if op is not None:  # both directions are up, and the service sees the operator
            op.heartbeat(lambda m: True)
            wait_matching(op.pub, what="the service's cmd subscriber")
            wait_for(lambda: service.stats().operators, what="the service to see the operator")
            # and it can arm: fused feedback refuses ARM until the FT300 streams (a busy
            # machine's paced loop got there after the first ARM: "FT300 silent")
            wait_for(functools.partial(_ft300_streaming, rig), what="an FT300 sample")
        return rig

    yield make
    for rig in made:
        rig.running.end()
        rig.service.close()
        if rig.op is not None:
            rig.op.close()


# -- the tests --------------------------------------------------------------------------------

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


def _param_set(pid: str, value: float) -> Msg:
    return qdd.MAVLink_param_set_message(US[0], US[1], pid.encode(), value,
                                         qdd.MAV_PARAM_TYPE_REAL32)


def _param_value(op: Operator, pid: str, start: int) -> Msg:
    return op.wait_for(lambda k, m: k == op.keys.ack and m.get_type() == "PARAM_VALUE"
                       and m.param_id == pid, start=start, what=f"PARAM_VALUE {pid}")


def test_parameters_list_read_set_refuse_and_persist(make_rig: RigFactory) -> None:
    rig = make_rig()
    op, app = rig.operator, rig.app
    mark = op.mark()
    op.put(qdd.MAVLink_param_request_list_message(US[0], US[1]))
    n = len(app.parameters())
    last = op.wait_for(lambda k, m: m.get_type() == "PARAM_VALUE" and m.param_index == n - 1,
                       start=mark, what="the last PARAM_VALUE")
    assert last.param_count == n
    mark = op.mark()
    op.put(_param_set("SAF_FORCE_LIM", 25.0))  # above the 20 N ceiling
    old = _param_value(op, "SAF_FORCE_LIM", mark)
    assert old.param_value == 15.0 and app.cfg.safety.force_limit_n == 15.0
    op.text("SAF_FORCE_LIM refused: safety.force_limit_n: must be within 1 .. 20",
            start=mark, key=op.keys.ack)
    mark = op.mark()
    op.put(_param_set("SAF_FORCE_LIM", 12.5))
    new = _param_value(op, "SAF_FORCE_LIM", mark)
    assert new.param_value == 12.5 and app.cfg.safety.force_limit_n == 12.5
    mark = op.mark()
    op.put(qdd.MAVLink_param_request_read_message(US[0], US[1], b"SAF_FORCE_LIM", -1))
    assert _param_value(op, "SAF_FORCE_LIM", mark).param_value == 12.5
    wait_for(lambda: rig.service.stats().params_saved >= 1, what="the parameters saved")
    assert "safety.force_limit_n = 12.5\n" in rig.params_path.read_text()
    mark = op.mark()
    op.put(_param_set("SAF_NOPE", 1.0))
    op.text("PARAM_SET refused: unknown parameter 'SAF_NOPE'", start=mark)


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


def _ft300_streaming(rig: Rig) -> bool:
    snap = rig.app.snapshot
    return snap is not None and math.isfinite(snap.measured_force_n)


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


@pytest.mark.parametrize(("changes", "key"), [
    ({"probe_rate_hz": 0.0}, "link.probe_rate_hz"),
    ({"probe_rate_hz": 5000.0}, "link.probe_rate_hz"),
    ({"system_id": 0}, "link.system_id"),
    ({"ring_capacity": 0}, "link.ring_capacity"),
    ({"operator_timeout_s": -1.0}, "link.operator_timeout_s"),
    ({"signing_key": "abc"}, "link.signing_key"),
    ({"signing_key": KEY.hex(), "signing_key_file": "/k"}, "link.signing_key_file"),
    ({"require_operator": "yes"}, "link.require_operator"),
    ({"params_path": ""}, "link.params_path"),
])
def test_config_errors_name_the_key(changes: dict[str, Any], key: str) -> None:
    with pytest.raises(ConfigError) as e:
        LinkServiceConfig(**changes)
    assert e.value.key == key


def test_signing_key_file(tmp_path: Path) -> None:
    raw, hexed, bad = tmp_path / "raw", tmp_path / "hex", tmp_path / "bad"
    raw.write_bytes(KEY)
    hexed.write_text(KEY.hex() + "\n")
    bad.write_text("nope")
    for p in (raw, hexed):
        s = LinkServiceConfig(signing_key_file=str(p)).signing()
        assert s is not None and s.secret_key == KEY
    for p in (bad, tmp_path / "missing"):
        with pytest.raises(ConfigError) as e:
            LinkServiceConfig(signing_key_file=str(p)).signing()
        assert e.value.key == "link.signing_key_file"
    assert LinkServiceConfig().signing() is None
    assert KEY.hex() not in repr(LinkServiceConfig(signing_key=KEY.hex()))
    assert LinkServiceConfig().operator_timeout("high-latency") == 120.0


def test_the_last_state_is_published_before_the_session_closes(
        make_rig: RigFactory) -> None:
    """A listener's last HEARTBEAT is the state the appliance ended in (issue 16: it used
    to be the last periodic beat's, ACTIVE, although the appliance had stopped)."""
    rig = make_rig(status_rate_hz=0.2)  # a beat to start with, the next 5 s later
    op = rig.operator
    op.heartbeat(lambda m: m.custom_mode == qdd.QDD_STATE_STANDBY)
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
