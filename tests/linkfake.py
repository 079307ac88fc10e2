"""A small fake appliance side of the link, for the operator, bridge and CLI tests.

:class:`FakeAppliance` speaks the wire contract on real zenoh keys, through the
real :class:`~qdd_appliance.link.outbox.Outbox` (so events get the history cache):
it publishes HEARTBEAT / QDD_PROBE_STATE on ``telemetry`` (:meth:`publish_status`,
or a thread at ``rate_hz``), QDD_EVENT + STATUSTEXT on ``events``, and answers
``cmd`` on ``ack``: COMMAND_LONG (request-id dedupe: a repeat is re-acked with its
first result and not executed again; expiry; SET_FORCE above 20 N refused with a
STATUSTEXT; RETRACT IN_PROGRESS then ACCEPTED), PARAM_REQUEST_LIST / _READ / SET
(bounds-checked; a refusal echoes the old value and says why). Knobs simulate a
lossy link: ``drop_commands`` copies are ignored, ``drop_acks`` acks are not sent,
``drop_list_indices`` are left out of the first list answer, ``mute`` answers nothing.

zenoh callbacks only queue; a worker thread answers (never zenoh in a callback).
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import zenoh

from qdd_appliance.link import builders, frames, keys, texts
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.frames import MavCodec, Message, SigningConfig
from qdd_appliance.link.outbox import Outbox
from qdd_appliance.link.session import LinkConfig, open_session

from .delayproxy import free_port
from .waiting import WAIT_S, holds_within, wait_for

SYSID, COMPID = 1, 25
FORCE_MAX_N = 20.0


@dataclass
class Param:
    value: float
    lo: float
    hi: float


def default_params() -> dict[str, Param]:
    return {"CTL_FORCE": Param(5.0, 0.5, 20.0), "CTL_KP": Param(0.02, 0.0, 5.0),
            "CTL_KI": Param(1.0, 0.0, 200.0), "SAF_FORCE_LIM": Param(12.0, 1.0, 20.0)}


@dataclass
class Seen:
    """What the fake received."""

    commands: list[mav2.MAVLink_command_long_message] = field(default_factory=list)
    executed: list[tuple[int, int, float]] = field(default_factory=list)  # cmd, rid, param1
    heartbeats: list[mav2.MAVLink_heartbeat_message] = field(default_factory=list)
    others: list[Message] = field(default_factory=list)


class FakeAppliance:
    def __init__(self, session: zenoh.Session, device: str = "bench", *,
                 signing: SigningConfig | None = None, rate_hz: float = 0.0,
                 state: int = mav2.QDD_STATE_STANDBY) -> None:
        self.keys = keys.device_keys(device)
        self.device = device
        self.session = session
        self.state = state
        self.params = default_params()
        self.seen = Seen()
        self.drop_commands = 0
        self.drop_acks = 0
        self.drop_list_indices: set[int] = set()
        self.mute = False
        if signing is not None:  # the device's own key, as the real appliance's
            signing = signing.for_device(device, SYSID)
        self._signing = signing
        self._tx = MavCodec(SYSID, COMPID, signing=signing,
                            clock=time.time if signing else None)
        self._rx = MavCodec(SYSID, COMPID, signing=signing,
                            clock=time.time if signing else None)
        self._answers: dict[int, tuple[int, int]] = {}
        self._event_seq = 0
        self._lock = threading.Lock()
        self._inbox: queue.Queue[bytes] = queue.Queue()
        self._stop = threading.Event()
        self.outbox = Outbox(session, capacity=512)
        self.outbox.start()
        self._token = session.liveliness().declare_token(self.keys.presence)
        self._sub = session.declare_subscriber(self.keys.cmd, self._on_cmd)
        self._threads = [threading.Thread(target=self._serve, daemon=True)]
        if rate_hz > 0:
            self._threads.append(threading.Thread(target=self._beat, args=(rate_hz,),
                                                  daemon=True))
        for t in self._threads:
            t.start()

    @property
    def rejected(self) -> int:
        return self._rx.counters.rejected()

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self._sub.undeclare()  # type: ignore[no-untyped-call]
        self._token.undeclare()  # type: ignore[no-untyped-call]
        holds_within(lambda: not self.outbox.stats().pending, 1.0)  # then stop it anyway
        self.outbox.stop()

    # -- publishing

    def offer(self, key: str, msg: Message) -> None:
        with self._lock:  # signed and queued in one order (the far end refuses replays)
            assert self.outbox.offer(key, self._tx.pack(msg))

    def publish_status(self, force: float = 4.9, setpoint: float = 5.0) -> None:
        armed = self.state in (mav2.QDD_STATE_ARMED, mav2.QDD_STATE_IN_CONTACT,
                               mav2.QDD_STATE_RELEASING)
        mav_state = mav2.MAV_STATE_ACTIVE if armed else mav2.MAV_STATE_STANDBY
        self.offer(self.keys.telemetry("HEARTBEAT"),
                   builders.heartbeat(self.state, armed=armed, system_status=mav_state))
        t = time.monotonic()
        self.offer(self.keys.telemetry("QDD_PROBE_STATE"), mav2.MAVLink_qdd_probe_state_message(
            frames.boot_us(t), setpoint, force, 0.1, math.nan, 41.9, 0.0, 0.01, 0.2, 0.21, 25.0,
            self.state, 0, 1000.0, 0))

    def event(self, text: str, to_state: int | None = None) -> int:
        self._event_seq += 1
        to = self.state if to_state is None else to_state
        self.offer(self.keys.events, builders.event(
            1.0, self._event_seq, from_state=self.state, to_state=to, fault_flags=0,
            cause=mav2.QDD_EVENT_CAUSE_COMMAND, text=text))
        self.state = to
        return self._event_seq

    def wait_published(self, timeout: float = WAIT_S) -> None:
        wait_for(lambda: not self.outbox.stats().pending, timeout,
                 lambda: f"the outbox to publish: {self.outbox.stats()}")

    def _beat(self, rate_hz: float) -> None:
        while not self._stop.wait(1.0 / rate_hz):
            self.publish_status()

    # -- serving

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        self._inbox.put(sample.payload.to_bytes())

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                payload = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            for msg in self._rx.parse(payload):
                self._dispatch(msg)

    def _dispatch(self, msg: Message) -> None:
        if isinstance(msg, mav2.MAVLink_heartbeat_message):
            self.seen.heartbeats.append(msg)
        elif isinstance(msg, mav2.MAVLink_command_long_message):
            self.seen.commands.append(msg)
            if not self.mute:
                self._command(msg)
        elif not self.mute:
            self.seen.others.append(msg)
            self._param(msg)

    def _ack(self, msg: mav2.MAVLink_command_long_message, result: int, reason: int = 0,
             text: str = "") -> None:
        rid = builders.decode_request_id(msg.param5)
        if text:
            self.offer(self.keys.ack, texts.statustext(mav2.MAV_SEVERITY_WARNING,
                                                        f"#{rid} {text}"))
        if self.drop_acks > 0 and result != mav2.MAV_RESULT_IN_PROGRESS:
            self.drop_acks -= 1
            return
        self.offer(self.keys.ack, builders.command_ack(
            msg.command, result, target_system=msg.get_srcSystem(),
            target_component=msg.get_srcComponent(), progress=reason, result_param2=rid))

    def _command(self, msg: mav2.MAVLink_command_long_message) -> None:
        if self.drop_commands > 0:
            self.drop_commands -= 1
            return
        rid = builders.decode_request_id(msg.param5)
        if rid in self._answers:
            result, reason = self._answers[rid]
            self._ack(msg, result, reason)
            return
        expiry = builders.decode_expiry(msg.param6, msg.param7)
        if expiry is None or expiry < time.time():
            self._answers[rid] = (mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_EXPIRED)
            self._ack(msg, mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_EXPIRED,
                      "refused: expired")
            return
        if msg.command == mav2.MAV_CMD_QDD_SET_FORCE and msg.param1 > FORCE_MAX_N:
            self._answers[rid] = (mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_RANGE)
            self._ack(msg, mav2.MAV_RESULT_DENIED, mav2.QDD_CMD_REASON_RANGE,
                      f"refused: {msg.param1:g} N is above {FORCE_MAX_N:g} N")
            return
        self.seen.executed.append((msg.command, rid, msg.param1))
        if msg.command == mav2.MAV_CMD_QDD_RETRACT:
            self._ack(msg, mav2.MAV_RESULT_IN_PROGRESS, 50)
            time.sleep(0.3)  # not a wait: the retract takes this long (the behaviour faked)
        if msg.command == mav2.MAV_CMD_QDD_ARM:
            self.state = mav2.QDD_STATE_ARMED
        self._answers[rid] = (mav2.MAV_RESULT_ACCEPTED, 0)
        self._ack(msg, mav2.MAV_RESULT_ACCEPTED)

    def _value(self, name: str) -> mav2.MAVLink_param_value_message:
        names = list(self.params)
        return mav2.MAVLink_param_value_message(
            name.encode(), self.params[name].value, mav2.MAV_PARAM_TYPE_REAL32, len(names),
            names.index(name))

    def _param(self, msg: Message) -> None:
        names = list(self.params)
        if isinstance(msg, mav2.MAVLink_param_request_list_message):
            for i, name in enumerate(names):
                if i in self.drop_list_indices:
                    self.drop_list_indices.discard(i)
                    continue
                self.offer(self.keys.ack, self._value(name))
        elif isinstance(msg, mav2.MAVLink_param_request_read_message):
            name = names[msg.param_index] if 0 <= msg.param_index < len(names) \
                else str(msg.param_id)
            if name in self.params:
                self.offer(self.keys.ack, self._value(name))
            else:
                self.offer(self.keys.ack, texts.statustext(  # the appliance's words
                    mav2.MAV_SEVERITY_WARNING,
                    f"unknown parameter {name!r} (index {msg.param_index})"))
        elif isinstance(msg, mav2.MAVLink_param_set_message):
            name = str(msg.param_id)
            p = self.params.get(name)
            if p is None:
                return
            if p.lo <= msg.param_value <= p.hi:
                p.value = msg.param_value
            else:
                self.offer(self.keys.ack, texts.statustext(
                    mav2.MAV_SEVERITY_WARNING,
                    f"{name} {msg.param_value:g} refused: not in [{p.lo:g}, {p.hi:g}]"))
            self.offer(self.keys.ack, self._value(name))


@dataclass
class Loopback:
    """The appliance's session, listening on a free loopback port, and its endpoint."""

    endpoint: str
    session: zenoh.Session

    def link(self, **kw: object) -> LinkConfig:
        """A LinkConfig that connects to this session."""
        return LinkConfig(connect=(self.endpoint,), **kw)  # type: ignore[arg-type]


@contextlib.contextmanager
def loopback() -> Iterator[Loopback]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    with open_session(LinkConfig(listen=(ep,))) as s:
        yield Loopback(ep, s)


@contextlib.contextmanager
def fake_appliance(lb: Loopback, device: str = "bench", **kw: object) -> Iterator[FakeAppliance]:
    app = FakeAppliance(lb.session, device, **kw)  # type: ignore[arg-type]
    try:
        yield app
    finally:
        app.close()

