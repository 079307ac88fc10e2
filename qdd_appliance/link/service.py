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
- zenoh's threads: the ``cmd`` callback (:mod:`.inbound`) and the presence callback
  (:mod:`.operators`) queue what arrives, bounded, and return at once;
- the service thread (``qdd-link-service``, woken by the inbox or every 10 ms): the
  inbox and the loop's verdicts (:mod:`.inbound`: COMMAND_ACK / PARAM_VALUE /
  STATUSTEXT on ``ack``), the events and telemetry (:mod:`.feed`: QDD_EVENT +
  STATUSTEXT on ``events``; QDD_PROBE_STATE, and at ``status_rate_hz`` HEARTBEAT,
  SYS_STATUS and QDD_LOOP_STATS, QDD_HIGH_LATENCY every ``high_latency_period_s``,
  each on ``telemetry/<MSG>``), the state and event-log queries (:mod:`.statequery`),
  all sent through the outbox (:mod:`.publisher`), whose own thread calls zenoh; what
  is skipped or refused is counted (:meth:`LinkService.stats`);
- the link watch thread (``qdd-link-watch``, every 10 ms): presence changes and the
  operators' heartbeat times, and nothing else, so no inbound traffic, however
  large or slow to parse, delays the link-loss decision;
- the main thread: :meth:`LinkService.flush` raises the service thread's error, if
  it failed (the link is then marked lost, so the link-loss policy runs).

Operators and link loss (:mod:`.operators`): the link is ok while at least one
present operator (its liveliness token and its own heartbeats) is heard within
``operator_timeout_s`` (``normal`` profile) or ``operator_timeout_high_latency_s``
(``high-latency``). On every change :attr:`Appliance.link_ok` is set (False: the safety
module's link-loss policy runs while energised) and a STATUSTEXT goes out on
``events``. Closing the service, or a failure of its threads, is losing the link.

A HEARTBEAT goes out at :meth:`LinkService.attach` (BOOT: before the self-test) and
at close (the final STANDBY or FAULT). Parameters: :mod:`.paramserve`; the replay state:
:mod:`.replay`; the command gate: :mod:`.commands`; force profiles: :mod:`.profileupload`.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import TracebackType
from typing import Any, Protocol

import zenoh

from ..config.link import LinkServiceConfig
from ..errors import LinkError
from ..safety.states import Event
from .acks import GateCounters
from .attached import AttachedAppliance
from .commands import CommandGate
from .dialect import qdd as mav2
from .feed import LinkHealth, TelemetryFeed
from .frames import LinkCounters, MavCodec
from .inbound import Inbound
from .keys import device_keys, operators_presence
from .operators import OperatorWatch
from .outbox import Outbox, OutboxStats, qos_for_key
from .params import ParamStore, ParamTable
from .paramserve import ParamServer
from .profileupload import UploadCounters
from .publisher import Publisher
from .replay import ReplayKeeper, ReplayStore
from .session import LinkConfig, open_session
from .statequery import StateQueries, state_document

SERVICE_PERIOD_S = 0.01  # the service thread runs at least this often
WATCH_PERIOD_S = 0.01  # the link watch looks at presence and heartbeats this often
CLOSE_DRAIN_S = 0.5  # close() lets the outbox publish what is queued for this long
JOIN_S = 5.0


class _Declared(Protocol):
    """A zenoh declaration (subscriber, liveliness token)."""

    def undeclare(self) -> object: ...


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
    profiles: UploadCounters | None = None  # profile items and PLAYs (.profileupload)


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
        self.gate = CommandGate(cfg.system_id, cfg.component_id, memory=cfg.command_memory,
                                max_ahead_s=cfg.max_command_ahead_s)
        self.store = ParamStore(cfg.params_path) if cfg.params_path else None
        replay_path = cfg.replay_path()
        self.replay = ReplayStore(replay_path) if replay_path else None
        self.codec = MavCodec(cfg.system_id, cfg.component_id)  # replaced in start()
        self._replay = ReplayKeeper(self.replay, self.gate, self.codec, wall=wall, say=say)
        self.table: ParamTable | None = None
        self._app: AttachedAppliance | None = None
        self._params: ParamServer | None = None
        self._session: zenoh.Session | None = None
        self._outbox: Outbox | None = None
        self._pub: Publisher | None = None
        self._queries: StateQueries | None = None
        self._declared: list[_Declared] = []
        self._started = self._closed = False
        self.feed = TelemetryFeed(self.keys, probe_rate_hz=cfg.probe_rate_hz,
                                  ring_capacity=cfg.ring_capacity,
                                  event_capacity=cfg.event_capacity,
                                  log_capacity=cfg.event_log)
        self.operators = OperatorWatch(cfg.operator_timeout(link.profile),
                                       require_operator=cfg.require_operator)
        self._thread: threading.Thread | None = None
        self._watch_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._watch_wake = threading.Event()
        self._error: BaseException | None = None
        self._reported = False
        self.link_ok = not cfg.require_operator
        self._link_losses = 0
        self._in = Inbound(cfg, self.keys.ack, self.gate, self._replay, self.operators,
                           wall=wall, monotonic=monotonic, say=say, wake=self._wake,
                           watch_wake=self._watch_wake, played=self.feed.played)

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
        self.codec = self._replay.codec = MavCodec(
            self.cfg.system_id, self.cfg.component_id, signing=signing, clock=self._wall)
        self._replay.restore(signing is not None)
        if self.store is not None:
            self.store.load()
            for problem in self.store.problems:
                self._say(f"link: parameter store: {problem}")
        self._started = True
        try:
            self._declare()
        except zenoh.ZError as exc:
            self.close()
            raise LinkError(f"cannot declare the link's keys: {exc}") from exc
        except BaseException:
            self.close()
            raise

    def _declare(self) -> None:
        self._session = s = open_session(self.link)
        self._declared.append(s.liveliness().declare_token(self.keys.presence))
        history = self.cfg.events_history
        self._outbox = Outbox(s, capacity=self.cfg.outbox_capacity,
                              qos=lambda key: qos_for_key(key, events_history=history))
        self._outbox.start()
        self._pub = Publisher(self.codec, self._outbox)
        self._in.bind(self.codec, self._pub)
        self._queries = StateQueries(s, self.keys.query("state"), self.keys.query("eventlog"))
        self._declared.append(self._queries)
        self._declared.append(s.declare_subscriber(self.keys.cmd, self._in.on_cmd))
        self._declared.append(s.liveliness().declare_subscriber(
            operators_presence(), self._on_presence, history=True))

    def attach(self, app: AttachedAppliance) -> None:
        """Serve ``app``: its parameters, its events, its verdicts; starts the service."""
        if self._app is not None:
            raise LinkError("the link service is already attached to an appliance")
        self.start()
        self._app = app
        self.feed.t0 = app.clock.now()
        self.table = ParamTable(app.parameters())
        for key in self.table.unmapped:
            self._say(f"link: parameter {key} has no MAVLink id; not exposed")
        self._params = ParamServer(app, self.table, self.store, self.keys.ack,
                                   put=self._in.param_reply, say=self._say)
        self._in.serve(app, self._params)
        app.link_ok = self.link_ok
        app.machine.listeners.append(self._on_event)
        self._publish_status()  # BOOT (the self-test has not run yet), for whoever listens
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
        c, pub, ops, params = self._in.counts, self._pub, self.operators, self._params
        return LinkServiceStats(
            link_ok=self.link_ok, operators=ops.operators,
            link_losses=self._link_losses, samples_dropped=self.feed.samples_dropped,
            events_dropped=self.feed.events_dropped,
            telemetry_skipped=pub.telemetry_skipped if pub else 0,
            unsent=dict(pub.unsent) if pub else {}, inbox_dropped=c["inbox_dropped"],
            oversized=c["oversized"], tokens=ops.tokens, presence_dropped=ops.presence_dropped,
            ignored=c["ignored"], bad_requests=c["bad_requests"],
            params_saved=params.saved if params else 0,
            param_save_errors=params.save_errors if params else 0,
            replay_saves=self._replay.saves, replay_save_errors=self._replay.save_errors,
            codec=replace(self.codec.counters), profiles=replace(self._in.uploads.counters),
            gate=replace(self.gate.counters, refused=dict(self.gate.counters.refused)),
            outbox=self._outbox.stats() if self._outbox is not None else None,
            error=repr(self._error) if self._error is not None else "")

    # -- the control loop's thread: hand over, never wait ----------------------------------

    def on_tick(self, now: float) -> None:
        """At the probe-state rate (by loop time): one sample into the ring."""
        self.feed.take_sample(now, self._app)

    def _on_event(self, ev: Event) -> None:
        if self._closed:  # stays in the machine's listeners: removing it could race
            return
        self.feed.take_event(ev)

    # -- zenoh's threads: enqueue, never wait ------------------------------------------------

    def _on_presence(self, sample: zenoh.Sample) -> None:
        if self.operators.on_presence(sample):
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
                    assert self._pub is not None
                    self.feed.publish_high_latency(self._pub, self.gate.last)
                    next_hl = max(next_hl + hl_period, now)
                self._wake.wait(SERVICE_PERIOD_S)
                self._wake.clear()
            self._cycle(self._mono())
            for ack in self.gate.abandon():
                self._in.send_ack(ack)
            if self._app is not None:  # the last state, for whoever listens (a final
                self._publish_status()  # STANDBY or FAULT, not the last 1 Hz beat's ACTIVE)
            self._replay.keep(self._mono(), urgent=True)
        except BaseException as exc:  # reported by flush(); the link is then lost
            self._fail(exc)

    def _fail(self, exc: BaseException) -> None:
        if self._error is None:
            self._error = exc
        self.link_ok = False
        if self._app is not None:
            self._app.link_ok = False

    def _cycle(self, now: float) -> None:
        assert self._pub is not None
        if self._in.serve_inbox():
            self._wake.set()  # more is waiting: come back after this cycle's output
        self._in.release_due()
        self._in.serve_replies()
        self.feed.publish_events(self._pub)
        if self._queries is not None and self._app is not None:
            self._queries.serve(self._pub, self.feed, self._state_document)
        self.feed.publish_samples(self._pub)
        for ack in self.gate.overdue(self._wall(), self.cfg.command_timeout_s):
            self._in.send_ack(ack)
        self._replay.keep(now)

    def _state_document(self) -> dict[str, Any]:
        assert self._app is not None
        return state_document(self._app, self.feed, self.table, device=self.link.device,
                              link_ok=self.link_ok, operators=self.operators.operators)

    def _publish_status(self) -> None:
        assert self._app is not None and self._pub is not None and self._outbox is not None
        self.feed.publish_status(self._pub, self._app, LinkHealth(
            self._outbox.stats(), self.codec.counters, self.gate.counters,
            self._in.counts["inbox_dropped"]))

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
        ok, why = self.operators.assess(now)
        if self._error is not None:
            ok, why = False, f"the link service failed: {self._error!r}"
        if ok == self.link_ok:
            return
        self.link_ok = ok
        if self._app is not None:
            self._app.link_ok = ok
        if ok:
            text, severity = "operator link back", mav2.MAV_SEVERITY_INFO
        else:
            self._link_losses += 1
            text, severity = f"operator link lost: {why}", mav2.MAV_SEVERITY_WARNING
        self._say(f"link: {text}")
        if self._pub is not None:
            self._pub.statustext(self.keys.events, severity, text, "events")


__all__ = ["LinkService", "LinkServiceConfig", "LinkServiceStats"]
