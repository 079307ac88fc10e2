"""The link service tests' rig: a real appliance on the virtual plant, and an operator.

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

from qdd_appliance.appliance.core import Appliance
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
from .waiting import wait_for, wait_matching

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


@pytest.fixture(name="make_rig")
def make_rig_fixture(tmp_path: Path) -> Iterator[RigFactory]:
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
            # any telemetry will do: at a low status rate the first HEARTBEAT may have gone
            # before the subscriber was up, and the next is a period away (5 s at 0.2 Hz)
            telemetry = op.keys.telemetry_all.removesuffix("*")
            op.wait_for(lambda k, m: k.startswith(telemetry), what="the device's telemetry")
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



def _ft300_streaming(rig: Rig) -> bool:
    snap = rig.app.snapshot
    return snap is not None and math.isfinite(snap.measured_force_n)
