"""The appliance's telemetry and events on their way out: :class:`TelemetryFeed`.

The control loop's thread hands over (one probe-state :class:`~.telemetry.Sample`
per period into a bounded ring, each state machine event into a bounded queue: full
drops and counts, never waits; the travel centring's requests as they come); the
service thread publishes them through a :class:`~.publisher.Publisher`: QDD_EVENT +
STATUSTEXT on ``events``, QDD_PROBE_STATE (QDD_CENTRING_REQUEST and its JSON on
``arm/centring`` when the centring asks), and when asked HEARTBEAT, SYS_STATUS,
QDD_LOOP_STATS and the high-latency summary, each on ``telemetry/<MSG>``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from ..control.centring import CentringRequest
from ..safety.states import Event, State
from . import telemetry
from .acks import GateCounters
from .attached import AttachedAppliance
from .builders import heartbeat
from .dialect import qdd as mav2
from .frames import LinkCounters
from .keys import DeviceKeys
from .outbox import OutboxStats
from .profileupload import PlayedIds
from .publisher import Publisher


@dataclass(frozen=True, slots=True)
class LinkHealth:
    """What SYS_STATUS reports besides the state: the link's own counters."""

    outbox: OutboxStats
    codec: LinkCounters
    gate: GateCounters
    inbox_dropped: int


class TelemetryFeed:
    """Hand-over from the loop (:meth:`take_sample`, :meth:`take_event`) and
    publishing on the service thread (the ``publish_*`` methods)."""

    def __init__(self, keys: DeviceKeys, *, probe_rate_hz: float, ring_capacity: int,
                 event_capacity: int, log_capacity: int = 1024) -> None:
        self.keys = keys
        self.ring: deque[telemetry.Sample] = deque()
        self.events: deque[Event] = deque()
        self.ring_capacity, self.event_capacity = ring_capacity, event_capacity
        self.samples_dropped = self.events_dropped = 0
        self.t0 = 0.0
        self.last_sample: telemetry.Sample | None = None
        self.interval = telemetry.Interval()
        #: the latest published QDD_EVENTs (the eventlog queryable answers from them)
        self.log: deque[mav2.MAVLink_qdd_event_message] = deque(maxlen=log_capacity)
        self.last_fault: Event | None = None  # the last event into FAULT
        self.played = PlayedIds()  # the uploaded profiles' ids (the link's commands set it)
        self._period = 1.0 / probe_rate_hz
        self._next_sample = -math.inf
        #: travel centring requests taken from the loop, to publish (bounded: oldest go)
        self.centring: deque[CentringRequest] = deque(maxlen=event_capacity)

    # -- the control loop's thread

    def take_sample(self, now: float, app: AttachedAppliance | None) -> None:
        """At the probe-state rate (by loop time): one sample into the ring; every tick,
        the travel centring's requests (few: a few a second while active)."""
        cen = app.centring if app is not None else None
        if cen is not None:
            while cen.outbox:
                self.centring.append(cen.outbox.popleft())
        if now < self._next_sample:
            return
        late = now - self._next_sample
        self._next_sample = now + self._period if late > self._period else \
            self._next_sample + self._period
        snap = app.snapshot if app is not None else None
        if app is None or snap is None:
            return
        if len(self.ring) >= self.ring_capacity:
            self.samples_dropped += 1
            return
        self.ring.append(telemetry.Sample(snap, app.estimate, app.motor.last_status,
                                          app.force_profile))

    def take_event(self, ev: Event) -> None:
        if len(self.events) >= self.event_capacity:
            self.events_dropped += 1
            return
        self.events.append(ev)

    # -- the service thread

    def publish_events(self, pub: Publisher) -> None:
        while self.events:
            ev = self.events.popleft()
            msg = telemetry.event_message(ev.t - self.t0, ev)
            self.log.append(msg)
            if ev.to_state is State.FAULT and ev.from_state is not State.FAULT:
                self.last_fault = ev
            pub.offer(self.keys.events, msg, "events")
            pub.statustext(self.keys.events, telemetry.event_severity(ev),
                           telemetry.event_text(ev), "events")
            self.interval.add_event(ev)

    def publish_samples(self, pub: Publisher) -> None:
        """QDD_PROBE_STATE, and the travel centring's requests: QDD_CENTRING_REQUEST and
        the same as JSON on ``qdd/D/arm/centring``."""
        while self.centring:
            r = self.centring.popleft()
            pub.offer(self.keys.telemetry("QDD_CENTRING_REQUEST"),
                      telemetry.centring_request(r.t - self.t0, r), "telemetry")
            pub.offer_bytes(self.keys.arm_centring, telemetry.centring_json(r.t - self.t0, r))
        key = self.keys.telemetry("QDD_PROBE_STATE")
        while self.ring:
            s = self.ring.popleft()
            pub.offer(key, telemetry.probe_state(s.snapshot.t - self.t0, s,
                                                 self.played.id_of), "telemetry")
            self.interval.add_sample(s.snapshot.force_n)
            self.last_sample = s

    def publish_status(self, pub: Publisher, app: AttachedAppliance, health: LinkHealth) -> None:
        """HEARTBEAT, SYS_STATUS and QDD_LOOP_STATS."""
        m = app.machine
        pub.offer(self.keys.telemetry("HEARTBEAT"),
                  heartbeat(int(m.state), armed=m.energised, system_status=m.mav_state),
                  "telemetry")
        ob = health.outbox
        drops = ob.dropped + pub.telemetry_skipped + self.samples_dropped
        pub.offer(self.keys.telemetry("SYS_STATUS"), telemetry.sys_status(
            healthy=m.state is not State.FAULT, drop_rate=drops / max(ob.offered + drops, 1),
            errors_comm=health.codec.rejected() + health.inbox_dropped,
            refused=sum(health.gate.refused.values()), telemetry_drops=drops), "telemetry")
        pub.offer(self.keys.telemetry("QDD_LOOP_STATS"),
                  telemetry.loop_stats(self._since_start(), app.last_loop_stats,
                                       telemetry_drops=drops, compute_s=app.compute_ring),
                  "telemetry")

    def publish_high_latency(self, pub: Publisher, last_command: tuple[int, int, int]) -> None:
        msg, hl2 = self.interval.messages(self._since_start(), self.last_sample,
                                          last_command=last_command)
        pub.offer(self.keys.telemetry("QDD_HIGH_LATENCY"), msg, "telemetry")
        pub.offer(self.keys.telemetry("HIGH_LATENCY2"), hl2, "telemetry")

    def _since_start(self) -> float:
        s = self.last_sample
        return (s.snapshot.t if s else self.t0) - self.t0


__all__ = ["LinkHealth", "TelemetryFeed"]
