"""The appliance's end of the remote link: :class:`LinkService`, a runner observer.

One service owns the zenoh side of one appliance: the session (from an injected
:class:`~.session.LinkConfig`), a liveliness token on ``qdd/<device>/presence``, an
:class:`~.outbox.Outbox`, a subscriber on ``qdd/<device>/cmd`` and a liveliness
subscriber (with history) on ``qdd/operator/*/presence``.

What runs where:

- the control loop's thread: :meth:`LinkService.on_tick` appends one
  :class:`~.telemetry.Sample` (three references) to a bounded ring at the probe-state
  rate, decimated by loop time (a full ring drops the sample, counted); the state
  machine listener appends each event to a bounded queue (full: dropped, counted);
  command and parameter replies (the loop's verdicts) are put on a queue. Nothing
  there packs, publishes or waits;
- zenoh's threads: the ``cmd`` callback drops a payload longer than
  ``MAX_CMD_PAYLOAD`` (2 KiB) before reading it (counted ``oversized``), and puts
  the others, with the operator name in the sample's attachment and the arrival
  time, on a bounded inbox (full: dropped, counted); the presence callback puts the
  change on a bounded queue of its own; both return at once;
- the service thread (``qdd-link-service``, woken by the inbox or every 10 ms):
  parses at most ``SERVE_BATCH`` payloads per cycle (:class:`~.frames.MavCodec`: a
  configured signing key is enforced, refusals are counted in
  :attr:`MavCodec.counters`), runs commands through the
  :class:`~.commands.CommandGate` and parameters through the
  :class:`~.params.ParamTable`, submits them to the appliance, turns the verdicts into
  COMMAND_ACK / PARAM_VALUE / STATUSTEXT on ``qdd/<device>/ack``, publishes events
  (QDD_EVENT + STATUSTEXT on ``qdd/<device>/events``), QDD_PROBE_STATE, and at
  ``status_rate_hz`` HEARTBEAT, SYS_STATUS and QDD_LOOP_STATS, and QDD_HIGH_LATENCY
  every ``high_latency_period_s``, each on ``qdd/<device>/telemetry/<MSG>``, all
  through the outbox, whose own thread calls zenoh. Telemetry is offered only while
  the outbox is below three quarters full, so events and acks find room; what is
  skipped or refused is counted (:meth:`LinkService.stats`);
- the link watch thread (``qdd-link-watch``, every 10 ms): presence changes and the
  operators' heartbeat times, and nothing else, so no inbound traffic, however
  large or slow to parse, delays the link-loss decision;
- the main thread: :meth:`LinkService.flush` raises the service thread's error, if
  it failed (the link is then marked lost, so the link-loss policy runs).

Operators and link loss: an operator ``<name>`` is *present* while its liveliness
token ``qdd/operator/<name>/presence`` exists **and** a valid HEARTBEAT (signed, when a
signing key is configured: the codec refuses the others) that names it in its zenoh
attachment has arrived since the token appeared; a token alone is not an operator.
It is *heard* while its last such heartbeat is younger than ``operator_timeout_s``
(``normal`` profile) or ``operator_timeout_high_latency_s`` (``high-latency``),
measured from the frame's arrival in zenoh's callback, not from when it was parsed.
The link is ok while at least one present operator is heard. Until an operator has
been present for the first time the link counts as ok (a bench demo without
operators is not released), unless ``require_operator`` is set: then it is lost
from the start. On every change :attr:`Appliance.link_ok` is set (False: the safety
module's link-loss policy runs while energised) and a STATUSTEXT goes out on
``events``. Closing the service, or a failure of its threads, is losing the link.
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import TracebackType
from typing import Protocol

import zenoh

from ..config.link import LinkServiceConfig
from ..errors import FrameError, LinkError, QddError
from ..queues import drain
from ..safety.machine import Verdict
from ..safety.states import Event, State
from . import telemetry
from .attached import AttachedAppliance
from .commands import Ack, CommandGate, GateCounters, Step
from .dialect import qdd as mav2
from .frames import LinkCounters, MavCodec, Message, heartbeat, statustext_chunks
from .keys import device_keys, operator_presence, operators_presence, validate_chunk
from .outbox import Outbox, OutboxStats, qos_for_key
from .params import (
    ParamEntry,
    ParamRequest,
    ParamStore,
    ParamStoreError,
    ParamTable,
    addressed_to,
)
from .replay import ReplayStateError, ReplayStore
from .session import LinkConfig, open_session

SERVICE_PERIOD_S = 0.01  # the service thread runs at least this often
WATCH_PERIOD_S = 0.01  # the link watch looks at presence and heartbeats this often
#: Payloads on ``cmd`` longer than this are dropped in zenoh's callback, unread: one
#: MAVLink 2 frame is at most 280 bytes, and the operators put one frame per sample.
MAX_CMD_PAYLOAD = 2048
#: A payload with this many bad candidate frames is garbage: the rest is not scanned.
MAX_BAD_CANDIDATES = 16
#: Payloads parsed per service cycle; then telemetry, acks and events go out again.
SERVE_BATCH = 32
#: An operator name in a sample's attachment is one key chunk of at most this many bytes.
MAX_OPERATOR_NAME = 64
PRESENCE_CAPACITY = 4096
#: A long text goes out whole, in up to this many STATUSTEXT chunks (MAVLink's limit).
MAX_TEXT_CHUNKS = 256
#: Signing timestamps alone (heartbeats) are saved at most this often; a change of the
#: command memory is saved at once, and a new command before it is executed.
REPLAY_SAVE_PERIOD_S = 1.0
TELEMETRY_FILL = 0.75  # telemetry is offered only while the outbox is below this fill
INBOX_CAPACITY = 256  # payloads waiting to be parsed: at 2 KiB each, well under a second
CLOSE_DRAIN_S = 0.5  # close() lets the outbox publish what is queued for this long
JOIN_S = 5.0
_PARAM_REQUESTS = (mav2.MAVLink_param_request_list_message,
                   mav2.MAVLink_param_request_read_message, mav2.MAVLink_param_set_message)


class _Declared(Protocol):
    """A zenoh declaration (subscriber, liveliness token)."""

    def undeclare(self) -> object: ...


@dataclass(frozen=True, slots=True)
class _CmdReply:
    token: int
    verdict: Verdict


@dataclass(frozen=True, slots=True)
class _ParamReply:
    entry: ParamEntry
    value: float
    verdict: Verdict
    now_value: float  # the parameter's value right after the loop handled the set


@dataclass(frozen=True)
class LinkServiceStats:
    """A snapshot of the service's counters."""

    link_ok: bool
    operators: tuple[str, ...]
    link_losses: int
    samples_dropped: int  # probe-state samples the loop could not hand over (ring full)
    events_dropped: int  # events the loop could not hand over (queue full)
    telemetry_skipped: int  # telemetry frames not offered (outbox nearly full)
    unsent: dict[str, int]  # events / ack frames the outbox refused, by kind
    inbox_dropped: int  # received payloads dropped (inbox full)
    oversized: int  # payloads on cmd longer than MAX_CMD_PAYLOAD, dropped unread
    tokens: int  # operator liveliness tokens present, backed by heartbeats or not
    presence_dropped: int  # presence changes dropped (their queue full)
    ignored: int  # received messages of other types, or from ourselves
    bad_requests: int  # received messages that could not be handled (each reported)
    params_saved: int
    param_save_errors: int
    replay_saves: int  # replay state files written
    replay_save_errors: int
    codec: LinkCounters
    gate: GateCounters
    outbox: OutboxStats | None
    error: str = ""


class LinkService:
    """The appliance's MAVLink-over-zenoh link (see the module). Use ``with`` or
    :meth:`start` / :meth:`close`; :meth:`attach` (the runner's) starts it if needed."""

    def __init__(self, link: LinkConfig, cfg: LinkServiceConfig | None = None, *,
                 wall: Callable[[], float] = time.time,
                 monotonic: Callable[[], float] = time.monotonic,
                 say: Callable[[str], None] = lambda _: None) -> None:
        self.link = link
        self.cfg = cfg = cfg or LinkServiceConfig()
        self.keys = device_keys(link.device)
        self._wall, self._mono, self._say = wall, monotonic, say
        self._timeout_s = cfg.operator_timeout(link.profile)
        self.gate = CommandGate(cfg.system_id, cfg.component_id, memory=cfg.command_memory,
                                max_ahead_s=cfg.max_command_ahead_s)
        self.store = ParamStore(cfg.params_path) if cfg.params_path else None
        replay_path = cfg.replay_path()
        self.replay = ReplayStore(replay_path) if replay_path else None
        self._replay_marks = (0, 0)  # (gate.changes, codec.stream_changes) last saved
        self._replay_saved = -math.inf
        self.codec = MavCodec(cfg.system_id, cfg.component_id)  # replaced in start()
        self.table: ParamTable | None = None
        self._app: AttachedAppliance | None = None
        self._t0 = 0.0
        self._session: zenoh.Session | None = None
        self._outbox: Outbox | None = None
        self._declared: list[_Declared] = []
        self._started = self._closed = False
        # handed over by the loop's thread
        self._ring: deque[telemetry.Sample] = deque()
        self._period = 1.0 / cfg.probe_rate_hz
        self._next_sample = -math.inf
        self._events: deque[Event] = deque()
        self._replies: queue.SimpleQueue[_CmdReply | _ParamReply] = queue.SimpleQueue()
        # handed over by zenoh's threads: frames (payload, operator named in the
        # attachment, arrival time) and presence changes (token key, appeared)
        self._inbox: queue.Queue[tuple[bytes, str, float]] = queue.Queue(INBOX_CAPACITY)
        self._presence_q: queue.Queue[tuple[str, bool]] = queue.Queue(PRESENCE_CAPACITY)
        # the service thread
        self._thread: threading.Thread | None = None
        self._watch_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._watch_wake = threading.Event()
        self._error: BaseException | None = None
        self._reported = False
        # operators: tokens (the watch thread's), heartbeats by name (the service
        # thread's, at arrival time), under one lock
        self._op_lock = threading.Lock()
        self._tokens: set[str] = set()
        self._heard_by: dict[str, float] = {}
        self._operators: tuple[str, ...] = ()
        self._ever = False
        self._tx_lock = threading.Lock()  # the codec's seq and signing, the chunk ids
        self.link_ok = not cfg.require_operator
        self._interval = telemetry.Interval()
        self._last_sample: telemetry.Sample | None = None
        self._chunk_id = 0
        self._counts = {"samples_dropped": 0, "events_dropped": 0, "telemetry_skipped": 0,
                        "inbox_dropped": 0, "ignored": 0, "bad_requests": 0, "link_losses": 0,
                        "params_saved": 0, "param_save_errors": 0, "oversized": 0,
                        "presence_dropped": 0, "anonymous_heartbeats": 0,
                        "replay_saves": 0, "replay_save_errors": 0}
        self._unsent: dict[str, int] = {}

    # -- lifecycle (main thread) -----------------------------------------------------------

    def start(self) -> None:
        """Open the session and declare everything; LinkError (or ConfigError for a bad
        signing key file) if that fails, with whatever was opened closed again."""
        if self._closed:
            raise LinkError("the link service is closed; make a new one")
        if self._started:
            return
        signing = self.cfg.signing()
        if signing is not None:  # this device's own key: frames for another fail here
            signing = signing.for_device(self.link.device, self.cfg.system_id)
        self.codec = MavCodec(self.cfg.system_id, self.cfg.component_id,
                              signing=signing, clock=self._wall)
        self._restore_replay(signing is not None)
        if self.store is not None:
            self.store.load()
            for problem in self.store.problems:
                self._say(f"link: parameter store: {problem}")
        self._started = True
        try:
            self._session = s = open_session(self.link)
            self._declared.append(s.liveliness().declare_token(self.keys.presence))
            history = self.cfg.events_history
            self._outbox = Outbox(s, capacity=self.cfg.outbox_capacity,
                                  qos=lambda key: qos_for_key(key, events_history=history))
            self._outbox.start()
            self._declared.append(s.declare_subscriber(self.keys.cmd, self._on_cmd))
            self._declared.append(s.liveliness().declare_subscriber(
                operators_presence(), self._on_presence, history=True))
        except zenoh.ZError as exc:
            self.close()
            raise LinkError(f"cannot declare the link's keys: {exc}") from exc
        except BaseException:
            self.close()
            raise

    def attach(self, app: AttachedAppliance) -> None:
        """Serve ``app``: its parameters, its events, its verdicts; starts the service."""
        if self._app is not None:
            raise LinkError("the link service is already attached to an appliance")
        self.start()
        self._app = app
        self._t0 = app.clock.now()
        self.table = ParamTable(app.parameters())
        for key in self.table.unmapped:
            self._say(f"link: parameter {key} has no MAVLink id; not exposed")
        app.link_ok = self.link_ok
        app.machine.listeners.append(self._on_event)
        self._thread = threading.Thread(target=self._run, name="qdd-link-service",
                                        daemon=True)
        self._watch_thread = threading.Thread(target=self._watch, name="qdd-link-watch",
                                              daemon=True)
        self._watch_thread.start()
        self._thread.start()

    def close(self) -> None:
        """Stop the service thread, answer what is pending (FAILED), publish what is
        queued (up to 0.5 s), undeclare, close the session. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._wake.set()
        self._watch_wake.set()
        for thread in (self._thread, self._watch_thread):
            if thread is not None:
                thread.join(JOIN_S)
        if self._app is not None:
            self._app.link_ok = False
        if self._outbox is not None:
            deadline = self._mono() + CLOSE_DRAIN_S
            while self._outbox.stats().pending and self._mono() < deadline:
                time.sleep(0.01)
        for item in reversed(self._declared):  # subscribers before the token
            with contextlib.suppress(zenoh.ZError):
                item.undeclare()
        self._declared.clear()
        if self._outbox is not None:
            self._outbox.stop()
        if self._session is not None:
            with contextlib.suppress(zenoh.ZError):
                self._session.close()  # type: ignore[no-untyped-call]  # zenoh's stub

    def __enter__(self) -> LinkService:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def flush(self) -> None:
        """Raise the service thread's failure (once); otherwise nothing to do here."""
        if self._error is not None and not self._reported:
            self._reported = True
            raise LinkError(f"the link service failed: {self._error!r}") from self._error

    def stats(self) -> LinkServiceStats:
        c = self._counts
        return LinkServiceStats(
            link_ok=self.link_ok, operators=self._operators,
            link_losses=c["link_losses"], samples_dropped=c["samples_dropped"],
            events_dropped=c["events_dropped"], telemetry_skipped=c["telemetry_skipped"],
            unsent=dict(self._unsent), inbox_dropped=c["inbox_dropped"],
            oversized=c["oversized"], tokens=len(self._tokens),
            presence_dropped=c["presence_dropped"],
            ignored=c["ignored"], bad_requests=c["bad_requests"],
            params_saved=c["params_saved"],
            param_save_errors=c["param_save_errors"], replay_saves=c["replay_saves"],
            replay_save_errors=c["replay_save_errors"], codec=replace(self.codec.counters),
            gate=replace(self.gate.counters, refused=dict(self.gate.counters.refused)),
            outbox=self._outbox.stats() if self._outbox is not None else None,
            error=repr(self._error) if self._error is not None else "")

    # -- the control loop's thread: hand over, never wait ----------------------------------

    def on_tick(self, now: float) -> None:
        """At the probe-state rate (by loop time): one sample into the ring."""
        if now < self._next_sample:
            return
        late = now - self._next_sample
        self._next_sample = now + self._period if late > self._period else \
            self._next_sample + self._period
        app = self._app
        snap = app.snapshot if app is not None else None
        if app is None or snap is None:
            return
        if len(self._ring) >= self.cfg.ring_capacity:
            self._counts["samples_dropped"] += 1
            return
        self._ring.append(telemetry.Sample(snap, app.estimate, app.motor.last_status))

    def _on_event(self, ev: Event) -> None:
        if self._closed:  # stays in the machine's listeners: removing it could race
            return
        if len(self._events) >= self.cfg.event_capacity:
            self._counts["events_dropped"] += 1
            return
        self._events.append(ev)

    # -- zenoh's threads: enqueue, never wait ------------------------------------------------

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        payload = sample.payload
        if len(payload) > MAX_CMD_PAYLOAD:  # before any copy or scan
            self._counts["oversized"] += 1
            return
        item = (payload.to_bytes(), _operator_named(sample.attachment), self._mono())
        try:
            self._inbox.put_nowait(item)
        except queue.Full:
            self._counts["inbox_dropped"] += 1
            return
        self._wake.set()

    def _on_presence(self, sample: zenoh.Sample) -> None:
        try:
            self._presence_q.put_nowait((str(sample.key_expr),
                                         sample.kind == zenoh.SampleKind.PUT))
        except queue.Full:
            self._counts["presence_dropped"] += 1
            return
        self._watch_wake.set()

    # -- the service thread ------------------------------------------------------------------

    def _run(self) -> None:
        next_status = self._mono()
        hl_period = self.cfg.high_latency_period_s
        next_hl = self._mono() + hl_period
        try:
            while not self._stop.is_set():
                now = self._mono()
                self._cycle(now)
                if now >= next_status:
                    self._publish_status()
                    next_status = max(next_status + 1.0 / self.cfg.status_rate_hz, now)
                if hl_period > 0 and now >= next_hl:
                    self._publish_high_latency()
                    next_hl = max(next_hl + hl_period, now)
                self._wake.wait(SERVICE_PERIOD_S)
                self._wake.clear()
            self._cycle(self._mono())
            for ack in self.gate.abandon():
                self._send_ack(ack)
            if self._app is not None:  # the last state, for whoever listens (a final
                self._publish_status()  # STANDBY or FAULT, not the last 1 Hz beat's ACTIVE)
            self._keep_replay(self._mono(), urgent=True)
        except BaseException as exc:  # reported by flush(); the link is then lost
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        if self._error is None:
            self._error = exc
        self.link_ok = False
        if self._app is not None:
            self._app.link_ok = False

    def _cycle(self, now: float) -> None:
        if self._serve_inbox(now):
            self._wake.set()  # more is waiting: come back after this cycle's output
        self._serve_replies()
        self._publish_events()
        self._publish_samples()
        for ack in self.gate.overdue(self._wall(), self.cfg.command_timeout_s):
            self._send_ack(ack)
        self._keep_replay(now)

    # publishing

    def _offer(self, key: str, msg: Message, kind: str) -> None:
        """Pack and offer ``msg``; ``kind`` "telemetry" yields to a filling outbox."""
        assert self._outbox is not None
        if kind == "telemetry" and (
                self._outbox.stats().pending >= TELEMETRY_FILL * self._outbox.capacity):
            self._counts["telemetry_skipped"] += 1
            return
        with self._tx_lock:  # the watch thread offers too
            try:
                frame = self.codec.pack(msg)
            except FrameError:
                self._unsent["unpackable"] = self._unsent.get("unpackable", 0) + 1
                return
            if not self._outbox.offer(key, frame) and kind != "telemetry":
                self._unsent[kind] = self._unsent.get(kind, 0) + 1

    def _statustext(self, key: str, severity: int, text: str, kind: str) -> None:
        with self._tx_lock:
            self._chunk_id = self._chunk_id % 0xFFFF + 1
            chunk_id = self._chunk_id
        for msg in statustext_chunks(severity, text, chunk_id=chunk_id,
                                     max_chunks=MAX_TEXT_CHUNKS):
            self._offer(key, msg, kind)

    def _publish_events(self) -> None:
        while self._events:
            ev = self._events.popleft()
            t = ev.t - self._t0
            self._offer(self.keys.events, telemetry.event_message(t, ev), "events")
            self._statustext(self.keys.events, telemetry.event_severity(ev),
                             telemetry.event_text(ev), "events")
            self._interval.add_event(ev)

    def _publish_samples(self) -> None:
        key = self.keys.telemetry("QDD_PROBE_STATE")
        while self._ring:
            s = self._ring.popleft()
            self._offer(key, telemetry.probe_state(s.snapshot.t - self._t0, s), "telemetry")
            self._interval.add_sample(s.snapshot.force_n)
            self._last_sample = s

    def _publish_status(self) -> None:
        app = self._app
        assert app is not None and self._outbox is not None
        m = app.machine
        self._offer(self.keys.telemetry("HEARTBEAT"),
                    heartbeat(int(m.state), armed=m.energised, system_status=m.mav_state),
                    "telemetry")
        ob = self._outbox.stats()
        drops = ob.dropped + self._counts["telemetry_skipped"] + \
            self._counts["samples_dropped"]
        self._offer(self.keys.telemetry("SYS_STATUS"), telemetry.sys_status(
            healthy=m.state is not State.FAULT, drop_rate=drops / max(ob.offered + drops, 1),
            errors_comm=self.codec.counters.rejected() + self._counts["inbox_dropped"],
            refused=sum(self.gate.counters.refused.values()), telemetry_drops=drops),
            "telemetry")
        t = (self._last_sample.snapshot.t if self._last_sample else self._t0) - self._t0
        self._offer(self.keys.telemetry("QDD_LOOP_STATS"),
                    telemetry.loop_stats(t, app.last_loop_stats, telemetry_drops=drops,
                                       compute_s=app.compute_ring),
                    "telemetry")

    def _publish_high_latency(self) -> None:
        s = self._last_sample
        t = (s.snapshot.t if s else self._t0) - self._t0
        msg = self._interval.message(t, s, last_command=self.gate.last)
        self._offer(self.keys.telemetry("QDD_HIGH_LATENCY"), msg, "telemetry")

    # receiving

    def _serve_inbox(self, now: float) -> bool:
        """Parse and handle up to SERVE_BATCH payloads; True if more are waiting."""
        for _ in range(SERVE_BATCH):
            try:
                data, who, arrived = self._inbox.get_nowait()
            except queue.Empty:
                return False
            for msg in self.codec.parse(data, give_up_after=MAX_BAD_CANDIDATES):
                try:
                    self._dispatch(msg, who, arrived)
                except (QddError, ValueError, TypeError, OverflowError) as exc:
                    self._counts["bad_requests"] += 1  # a trust boundary: carry on
                    self._say(f"link: {msg.get_type()} not handled: {exc}")
        return not self._inbox.empty()

    def _dispatch(self, msg: Message, who: str, arrived: float) -> None:
        cfg = self.cfg
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (cfg.system_id, cfg.component_id):
            self._counts["ignored"] += 1
        elif isinstance(msg, mav2.MAVLink_heartbeat_message):
            self._heartbeat(who, arrived)
        elif isinstance(msg, mav2.MAVLink_command_long_message):
            self._command(msg)
        elif isinstance(msg, _PARAM_REQUESTS) and addressed_to(msg, cfg.system_id,
                                                              cfg.component_id):
            self._param(msg)
        else:
            self._counts["ignored"] += 1

    def _heartbeat(self, who: str, arrived: float) -> None:
        """A valid heartbeat (the codec refused unsigned ones when signing is on) from the
        operator ``who`` names; one that names nobody backs no token."""
        if not who:
            self._counts["anonymous_heartbeats"] += 1
            return
        with self._op_lock:
            if len(self._heard_by) < PRESENCE_CAPACITY or who in self._heard_by:
                self._heard_by[who] = max(self._heard_by.get(who, -math.inf), arrived)
        self._watch_wake.set()

    # commands

    def _command(self, msg: mav2.MAVLink_command_long_message) -> None:
        decision = self.gate.receive(msg, self._wall())
        if decision is None:
            return
        if decision.ack is not None:
            self._send_ack(decision.ack)
        elif decision.step is not None:
            self._keep_replay(self._mono(), urgent=True)  # remembered before it runs
            self._submit(decision.token, decision.step)

    def _submit(self, token: int, step: Step) -> None:
        assert self._app is not None
        put, wake = self._replies.put, self._wake.set

        def reply(verdict: Verdict) -> None:  # the loop's thread: one put, one flag
            put(_CmdReply(token, verdict))
            wake()  # answer now, not at the service thread's next 10 ms cycle

        self._app.submit(step.command, step.value, reply=reply)

    def _send_ack(self, ack: Ack) -> None:
        self._offer(self.keys.ack, ack.message(), "ack")
        if ack.text:
            self._statustext(self.keys.ack, ack.severity, ack.text, "ack")

    def _serve_replies(self) -> None:
        for reply in drain(self._replies):
            if isinstance(reply, _CmdReply):
                nxt = self.gate.advance(reply.token, reply.verdict, self._wall())
                if isinstance(nxt, Step):
                    self._submit(reply.token, nxt)
                elif nxt is not None:
                    self._keep_replay(self._mono(), urgent=True)  # saved, then answered
                    self._send_ack(nxt)
            else:
                self._param_answer(reply)

    # parameters

    def _param(self, msg: ParamRequest) -> None:
        app, table = self._app, self.table
        assert app is not None and table is not None
        if isinstance(msg, mav2.MAVLink_param_request_list_message):
            for pv in table.list_messages(app.parameters()):
                self._offer(self.keys.ack, pv, "ack")
        elif isinstance(msg, mav2.MAVLink_param_request_read_message):
            entry = table.lookup(msg.param_id, msg.param_index)
            if entry is None:
                self._statustext(self.keys.ack, mav2.MAV_SEVERITY_WARNING,
                                 f"unknown parameter {msg.param_id!r} "
                                 f"(index {msg.param_index})", "ack")
                return
            self._offer(self.keys.ack, table.value_message(
                entry, app.parameters().get(entry.key, math.nan)), "ack")
        else:
            self._param_set(msg)

    def _param_set(self, msg: mav2.MAVLink_param_set_message) -> None:
        app, table = self._app, self.table
        assert app is not None and table is not None
        parsed = table.parse_set(msg)
        if isinstance(parsed, str):
            known = table.by_id(msg.param_id)
            if known is not None:  # answered with the old value, as any refusal
                self._offer(self.keys.ack, table.value_message(
                    known, app.parameters().get(known.key, math.nan)), "ack")
            self._statustext(self.keys.ack, mav2.MAV_SEVERITY_WARNING,
                             f"PARAM_SET refused: {parsed}", "ack")
            return
        entry, value = parsed
        put, params, wake = self._replies.put, app.parameters, self._wake.set

        def reply(verdict: Verdict) -> None:  # the loop's thread: one dict copy, one put
            put(_ParamReply(entry, value, verdict, params().get(entry.key, math.nan)))
            wake()

        app.submit_param(entry.key, value, reply=reply)

    def _param_answer(self, r: _ParamReply) -> None:
        assert self.table is not None
        self._offer(self.keys.ack, self.table.value_message(r.entry, r.now_value), "ack")
        if not r.verdict.accepted:
            self._statustext(self.keys.ack, mav2.MAV_SEVERITY_WARNING,
                             f"{r.entry.param_id} refused: {r.verdict.reason}", "ack")
            return
        if self.store is None:
            return
        try:
            self.store.set(r.entry.key, r.value)
        except ParamStoreError as exc:
            self._counts["param_save_errors"] += 1
            self._statustext(self.keys.ack, mav2.MAV_SEVERITY_ERROR,
                             f"{r.entry.param_id} applied, not saved: {exc}", "ack")
            self._say(f"link: {exc}")
        else:
            self._counts["params_saved"] += 1

    # replay state

    def _restore_replay(self, signed: bool) -> None:
        if self.replay is None:
            if signed:
                self._say("link: the replay state is not kept (no link.replay_state_path "
                          "or link.params_path): a restart forgets signing timestamps and "
                          "answered commands")
            return
        loaded = self.replay.load()
        for problem in self.replay.problems:
            self._say(f"link: replay state: {problem}")
        if self.replay.lost:  # nothing signed before now can be told from a replay
            self.codec.refuse_signed_before(self._wall())
        self.codec.restore_streams(loaded.streams)
        self.gate.restore(loaded.remembered, self._wall())
        self._replay_marks = (self.gate.changes, self.codec.stream_changes)

    def _keep_replay(self, now: float, *, urgent: bool = False) -> None:
        """Save the replay state if it changed: at once for the command memory (or
        ``urgent``), at most every REPLAY_SAVE_PERIOD_S for signing timestamps alone."""
        if self.replay is None:
            return
        marks = (self.gate.changes, self.codec.stream_changes)
        if marks == self._replay_marks:
            return
        if (not urgent and marks[0] == self._replay_marks[0]
                and now - self._replay_saved < REPLAY_SAVE_PERIOD_S):
            return
        self._replay_saved = now
        wall = self._wall()
        try:
            self.replay.save(self.codec.streams(), self.gate.remembered(wall), saved_at=wall)
        except ReplayStateError as exc:
            self._counts["replay_save_errors"] += 1
            self._say(f"link: {exc}")
            return
        self._counts["replay_saves"] += 1
        self._replay_marks = marks

    # operators

    def _watch(self) -> None:
        """The link watch thread: presence changes and heartbeat ages, nothing else, so
        no amount of inbound traffic can delay the link-loss decision."""
        try:
            while not self._stop.is_set():
                self._watch_once(self._mono())
                self._watch_wake.wait(WATCH_PERIOD_S)
                self._watch_wake.clear()
        except BaseException as exc:  # reported by flush(); the link is then lost
            self._fail(exc)

    def _watch_once(self, now: float) -> None:
        for key, appeared in drain(self._presence_q):
            name = _token_name(key)
            with self._op_lock:
                if appeared:
                    self._tokens.add(key)
                else:
                    self._tokens.discard(key)
                    self._heard_by.pop(name, None)  # back again: it must beat anew
        with self._op_lock:
            heard = {key: self._heard_by[_token_name(key)] for key in self._tokens
                     if _token_name(key) in self._heard_by}
            if len(self._heard_by) > len(heard) + 64:  # names heard that hold no token
                for name in [n for n, t in self._heard_by.items()
                             if now - t > self._timeout_s
                             and operator_presence(n) not in self._tokens]:
                    del self._heard_by[name]
        self._operators = tuple(sorted(heard))
        if heard:
            self._ever = True
        last = max(heard.values(), default=-math.inf)
        if self._error is not None:
            ok, why = False, f"the link service failed: {self._error!r}"
        elif not self._ever:
            ok, why = not self.cfg.require_operator, "no operator has connected yet"
        elif not heard:
            ok, why = False, "no operator present"
        elif now - last > self._timeout_s:
            ok, why = False, f"no operator heartbeat for {now - last:.1f} s"
        else:
            ok, why = True, ""
        if ok == self.link_ok:
            return
        self.link_ok = ok
        if self._app is not None:
            self._app.link_ok = ok
        if ok:
            text, severity = "operator link back", mav2.MAV_SEVERITY_INFO
        else:
            self._counts["link_losses"] += 1
            text, severity = f"operator link lost: {why}", mav2.MAV_SEVERITY_WARNING
        self._say(f"link: {text}")
        if self._outbox is not None:
            self._statustext(self.keys.events, severity, text, "events")


def _token_name(key: str) -> str:
    """The operator name in ``qdd/operator/<name>/presence``."""
    parts = key.split("/")
    return parts[2] if len(parts) == 4 else key


def _operator_named(attachment: zenoh.ZBytes | None) -> str:
    """The operator a sample's attachment names ("" for none, or not a valid name)."""
    if attachment is None or len(attachment) > MAX_OPERATOR_NAME:
        return ""
    try:
        return validate_chunk(attachment.to_bytes().decode("ascii"), key="attachment")
    except (UnicodeDecodeError, QddError):
        return ""


__all__ = ["LinkService", "LinkServiceConfig", "LinkServiceStats"]
