"""What arrives on ``qdd/<device>/cmd`` and what answers it: :class:`Inbound`.

zenoh's callback (:meth:`Inbound.on_cmd`) drops a payload longer than
``MAX_CMD_PAYLOAD`` before reading it (counted ``oversized``) and puts the others,
with the operator named in the sample's attachment and the arrival time, on a
bounded inbox (full: dropped, counted); it returns at once. The service thread
parses at most ``SERVE_BATCH`` payloads per cycle (:meth:`Inbound.serve_inbox`),
hands heartbeats to the :class:`~.operators.OperatorWatch`, commands to the
:class:`~.commands.CommandGate` and the appliance, force profile items to the
:class:`~.profileupload.ProfileUploads` (a PLAY_PROFILE the gate admits takes its
profile from there at once, so a time-tagged one waits with it), parameter requests
to the :class:`~.paramserve.ParamServer`, and turns the loop's verdicts
(:meth:`Inbound.serve_replies`) into COMMAND_ACK / PARAM_VALUE / STATUSTEXT on ``ack``.
A message that cannot be handled is counted and reported, and the link carries on.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from ..config.link import LinkServiceConfig
from ..control.forceprofile import ForceProfile
from ..errors import QddError
from ..queues import drain
from ..safety.machine import Verdict
from .acks import Ack
from .attached import AttachedAppliance
from .commands import CommandGate
from .dialect import qdd as mav2
from .frames import MavCodec, Message
from .operators import OperatorWatch, operator_named
from .params import addressed_to
from .paramserve import PARAM_REQUESTS, ParamReply, ParamServer
from .profileupload import PlayedIds, ProfileUploads
from .publisher import Publisher
from .replay import ReplayKeeper
from .steps import PROFILE_STEP, PROFILE_STOP_STEP, Step

#: Payloads on ``cmd`` longer than this are dropped in zenoh's callback, unread: one
#: MAVLink 2 frame is at most 280 bytes, and the operators put one frame per sample.
MAX_CMD_PAYLOAD = 2048
#: A payload with this many bad candidate frames is garbage: the rest is not scanned.
MAX_BAD_CANDIDATES = 16
#: Payloads parsed per service cycle; then telemetry, acks and events go out again.
SERVE_BATCH = 32
INBOX_CAPACITY = 256  # payloads waiting to be parsed: at 2 KiB each, well under a second


@dataclass(frozen=True, slots=True)
class _CmdReply:
    token: int
    verdict: Verdict


class Inbound:
    """The inbox, the loop's replies, and the handling of both (see the module).
    :meth:`bind` (the codec and publisher, at start) and :meth:`serve` (the
    appliance and its parameters, at attach) come before any use."""

    def __init__(self, cfg: LinkServiceConfig, ack_key: str, gate: CommandGate,
                 replay: ReplayKeeper, operators: OperatorWatch, *,
                 wall: Callable[[], float], monotonic: Callable[[], float],
                 say: Callable[[str], None], wake: threading.Event,
                 watch_wake: threading.Event, played: PlayedIds | None = None) -> None:
        self.cfg, self.ack_key, self.gate = cfg, ack_key, gate
        self.replay, self.operators = replay, operators
        self._wall, self._mono, self._say = wall, monotonic, say
        self._wake, self._watch_wake = wake, watch_wake
        self.inbox: queue.Queue[tuple[bytes, str, float]] = queue.Queue(INBOX_CAPACITY)
        self.replies: queue.SimpleQueue[_CmdReply | ParamReply] = queue.SimpleQueue()
        self.counts = {"inbox_dropped": 0, "ignored": 0, "bad_requests": 0, "oversized": 0}
        self.uploads = ProfileUploads(cfg.system_id, cfg.component_id)
        self.played = PlayedIds() if played is None else played
        #: admitted PLAY_PROFILEs: their profile (or why there is none), by gate token
        self._profiles: dict[int, tuple[ForceProfile | None, str, int]] = {}
        self.codec: MavCodec | None = None
        self.pub: Publisher | None = None
        self.app: AttachedAppliance | None = None
        self.params: ParamServer | None = None

    def bind(self, codec: MavCodec, pub: Publisher) -> None:
        self.codec, self.pub = codec, pub

    def serve(self, app: AttachedAppliance, params: ParamServer) -> None:
        self.app, self.params = app, params

    def param_reply(self, r: ParamReply) -> None:
        """The loop's thread: one put, one flag."""
        self.replies.put(r)
        self._wake.set()

    # -- zenoh's thread

    def on_cmd(self, sample: zenoh.Sample) -> None:
        payload = sample.payload
        if len(payload) > MAX_CMD_PAYLOAD:  # before any copy or scan
            self.counts["oversized"] += 1
            return
        item = (payload.to_bytes(), operator_named(sample.attachment), self._mono())
        try:
            self.inbox.put_nowait(item)
        except queue.Full:
            self.counts["inbox_dropped"] += 1
            return
        self._wake.set()

    # -- the service thread

    def serve_inbox(self) -> bool:
        """Parse and handle up to SERVE_BATCH payloads; True if more are waiting."""
        assert self.codec is not None
        for _ in range(SERVE_BATCH):
            try:
                data, who, arrived = self.inbox.get_nowait()
            except queue.Empty:
                return False
            for msg in self.codec.parse(data, give_up_after=MAX_BAD_CANDIDATES):
                try:
                    self._dispatch(msg, who, arrived)
                except (QddError, ValueError, TypeError, OverflowError) as exc:
                    self.counts["bad_requests"] += 1  # a trust boundary: carry on
                    self._say(f"link: {msg.get_type()} not handled: {exc}")
        return not self.inbox.empty()

    def _dispatch(self, msg: Message, who: str, arrived: float) -> None:
        cfg = self.cfg
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (cfg.system_id, cfg.component_id):
            self.counts["ignored"] += 1
        elif isinstance(msg, mav2.MAVLink_heartbeat_message):
            if self.operators.heard(who, arrived):  # signed, when signing is on
                self._watch_wake.set()
        elif isinstance(msg, mav2.MAVLink_command_long_message):
            self._command(msg)
        elif isinstance(msg, mav2.MAVLink_qdd_force_profile_item_message):
            self.uploads.item(msg)
        elif isinstance(msg, PARAM_REQUESTS) and addressed_to(msg, cfg.system_id,
                                                             cfg.component_id):
            assert self.params is not None and self.pub is not None
            self.params.request(self.pub, msg)
        else:
            self.counts["ignored"] += 1

    def _command(self, msg: mav2.MAVLink_command_long_message) -> None:
        decision = self.gate.receive(msg, self._wall())
        if decision is None:
            return
        for ack in decision.superseded:  # waiting ones it replaces: never run
            self.send_ack(ack)
        if decision.token and int(msg.command) == mav2.MAV_CMD_QDD_PLAY_PROFILE:
            self._take_profile(decision.token, msg)
        if decision.superseded or (decision.ack is not None and decision.token):
            self.replay.keep(self._mono(), urgent=True)  # remembered before it is answered
        if decision.ack is not None:
            self.send_ack(decision.ack)
        elif decision.step is not None:
            self.replay.keep(self._mono(), urgent=True)  # remembered before it runs
            self._submit(decision.token, decision.step)

    def _take_profile(self, token: int, msg: mav2.MAVLink_command_long_message) -> None:
        """The uploaded profile a PLAY_PROFILE names, kept until it is submitted."""
        pid = int(msg.param1)
        profile, why = self.uploads.take((msg.get_srcSystem(), msg.get_srcComponent()), pid,
                                         int(msg.param2))
        for old in [t for t in self._profiles if not self.gate.waiting(t)]:
            del self._profiles[old]  # superseded while time-tagged: they never run
        self._profiles[token] = (profile, why, pid)

    def _submit(self, token: int, step: Step) -> None:
        assert self.app is not None
        put, wake = self.replies.put, self._wake.set

        def reply(verdict: Verdict) -> None:  # the loop's thread: one put, one flag
            put(_CmdReply(token, verdict))
            wake()  # answer now, not at the service thread's next 10 ms cycle

        if step.command == PROFILE_STOP_STEP:
            self.app.submit_profile(None, reply=reply)
        elif step.command == PROFILE_STEP:
            profile, why, pid = self._profiles.pop(token, (None, "the profile was not kept", 0))
            if profile is None:
                reply(Verdict.no(why))  # nothing reaches the appliance
            else:
                self.played.played(profile, pid)
                self.app.submit_profile(profile, reply=reply)
        else:
            self.app.submit(step.command, step.value, reply=reply)

    def release_due(self) -> None:
        """Hand the time-tagged commands whose time has come to the appliance."""
        for token, step in self.gate.due(self._wall()):
            self._submit(token, step)

    def send_ack(self, ack: Ack) -> None:
        assert self.pub is not None
        self.pub.offer(self.ack_key, ack.message(), "ack")
        if ack.text:
            self.pub.statustext(self.ack_key, ack.severity, ack.text, "ack")

    def serve_replies(self) -> None:
        for reply in drain(self.replies):
            if isinstance(reply, _CmdReply):
                nxt = self.gate.advance(reply.token, reply.verdict, self._wall())
                if isinstance(nxt, Step):
                    self._submit(reply.token, nxt)
                elif nxt is not None:
                    self.replay.keep(self._mono(), urgent=True)  # saved, then answered
                    self.send_ack(nxt)
            elif self.params is not None and self.pub is not None:
                self.params.answer(self.pub, reply)


__all__ = ["INBOX_CAPACITY", "MAX_BAD_CANDIDATES", "MAX_CMD_PAYLOAD", "SERVE_BATCH", "Inbound"]
