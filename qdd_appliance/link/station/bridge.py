"""``qdd bridge udp``: MAVLink between one appliance's zenoh keys and a UDP ground station.

For MAVProxy (``--master=udpin:HOST:PORT``) or QGroundControl (which listens on
UDP 14550). :class:`UdpBridge` relays:

- zenoh -> UDP: every frame on ``qdd/<dev>/telemetry/*``, ``qdd/<dev>/events``
  and ``qdd/<dev>/ack``, verbatim (the appliance's ids, ``seq`` and signature
  survive), one datagram each, sent from the zenoh callback on a non-blocking
  socket (a full socket buffer drops the datagram and counts it);
- UDP -> zenoh: datagrams from the ground station, parsed
  (:class:`~qdd_appliance.link.frames.MavCodec`: CRC and framing; signatures
  are left for the appliance to check) and forwarded verbatim to
  ``qdd/<dev>/cmd``, for COMMAND_LONG, the PARAM_* requests, HEARTBEAT and
  QDD_FORCE_PROFILE_ITEM (a profile upload: the appliance's own checks, signing and
  size cap apply to it as to any operator's) only; every other message is dropped
  and counted by name. Each carries the bridge's operator name as its zenoh
  attachment (``operator``), so the ground station's heartbeats back the bridge's
  presence token.

The socket is a *connected* UDP socket: the kernel picks the local address on
the route to ``HOST`` (127.0.0.1 for a loopback ground station), sends only to
``HOST:PORT`` and delivers only datagrams from ``HOST:PORT``, so the bridge
neither binds a wildcard address nor answers anyone else. A ground station that
is not up yet: the kernel reports "connection refused" on the next send or receive;
counted (``refused``), never fatal.
"""

from __future__ import annotations

import socket
import threading
from dataclasses import dataclass, field, replace
from types import TracebackType

import zenoh

from ...errors import LinkError
from .. import keys
from ..frames import MavCodec
from ..outbox import qos_for_key
from ..session import matching, undeclare

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 14550
#: Messages a ground station may send to the appliance.
FORWARDED = frozenset({"COMMAND_LONG", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ",
                       "PARAM_SET", "HEARTBEAT", "QDD_FORCE_PROFILE_ITEM"})
_RECV_POLL_S = 0.2
_DATAGRAM = 65535


def parse_hostport(text: str, default_port: int = DEFAULT_PORT) -> tuple[str, int]:
    """``HOST:PORT`` (or ``HOST``) as a pair; LinkError if malformed."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = text, str(default_port)
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not host or not 1 <= port <= 65535:
        raise LinkError(f"{text!r} is not HOST:PORT (a port in 1..65535)")
    return host, port


@dataclass
class BridgeStats:
    """What crossed the bridge, and what did not."""

    to_udp: int = 0  # frames sent to the ground station
    to_udp_failed: int = 0  # not sent: buffer full, or a refusal reported on send
    refused: int = 0  # "connection refused" (nobody listens at HOST:PORT), either side
    from_udp: int = 0  # datagrams received
    forwarded: int = 0  # messages put on qdd/<dev>/cmd
    forward_failed: int = 0
    dropped: dict[str, int] = field(default_factory=dict)  # by message name
    rejected: int = 0  # frames the codec refused (CRC, framing, unknown id)

    def as_json(self) -> dict[str, object]:
        return {"to_udp": self.to_udp, "to_udp_failed": self.to_udp_failed, "refused": self.refused,
                "from_udp": self.from_udp, "forwarded": self.forwarded,
                "forward_failed": self.forward_failed, "dropped": dict(self.dropped),
                "rejected": self.rejected}


class UdpBridge:
    """Relays one device between zenoh and ``host:port``; :meth:`start`, :meth:`stop`."""

    def __init__(self, session: zenoh.Session, device: str, host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT, *, operator: str = "") -> None:
        self.keys = keys.device_keys(device)
        self.device = device
        #: the presence name the forwarded frames carry (zenoh attachment): the ground
        #: station's heartbeats then back this bridge's liveliness token
        self._attachment = keys.validate_chunk(operator, key="link.operator").encode() \
            if operator else None
        self._session = session
        self._lock = threading.Lock()
        self._stats = BridgeStats()
        self._codec = MavCodec(255, 191)  # parse only
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._subs: list[zenoh.Subscriber[None]] = []
        self._pub: zenoh.Publisher | None = None
        try:
            addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
            self._sock = socket.socket(addr[0], socket.SOCK_DGRAM)
            self._sock.connect(addr[4])
        except OSError as exc:
            raise LinkError(f"cannot open UDP to {host}:{port}: {exc}") from exc
        self._sock.settimeout(_RECV_POLL_S)
        self.local_address: tuple[str, int] = self._sock.getsockname()[:2]
        self.peer_address: tuple[str, int] = self._sock.getpeername()[:2]

    def stats(self) -> BridgeStats:
        with self._lock:
            return replace(self._stats, dropped=dict(self._stats.dropped))

    def reaches_appliance(self) -> bool:
        """Whether a subscriber on the device's command key is known (the appliance
        is up and its declaration reached us); until then a forwarded frame is lost."""
        pub = self._pub
        if pub is None:
            return False
        try:
            return matching(pub)
        except zenoh.ZError:
            return False

    # -- lifetime

    def start(self) -> None:
        if self._thread is not None:
            raise LinkError("the bridge was already started")
        q = qos_for_key(self.keys.cmd)
        try:
            self._pub = self._session.declare_publisher(
                self.keys.cmd, encoding=zenoh.Encoding(keys.MAVLINK_ENCODING),
                congestion_control=q.congestion_control, priority=q.priority,
                express=q.express)
            for key in (self.keys.telemetry_all, self.keys.events, self.keys.ack):
                self._subs.append(self._session.declare_subscriber(key, self._to_udp))
        except zenoh.ZError as exc:
            self.stop()
            raise LinkError(f"cannot declare the bridge's keys: {exc}") from exc
        self._thread = threading.Thread(target=self._from_udp, daemon=True,
                                        name=f"qdd-bridge-{self.device}")
        self._thread.start()

    def stop(self) -> None:
        """Undeclare, stop the receiver, close the socket (before closing the session)."""
        self._stop.set()
        for sub in self._subs:
            undeclare(sub)
        self._subs.clear()
        if self._thread is not None:
            self._thread.join(2.0)
        undeclare(self._pub)
        self._pub = None
        self._sock.close()

    def __enter__(self) -> UdpBridge:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None,
                 exc: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()

    # -- zenoh -> UDP (zenoh threads)

    def _to_udp(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        refused = False
        try:
            self._sock.send(payload, socket.MSG_DONTWAIT)
            ok = True
        except OSError as exc:  # buffer full, refused (no ground station yet), closed
            ok, refused = False, isinstance(exc, ConnectionRefusedError)
        with self._lock:
            if ok:
                self._stats.to_udp += 1
            else:
                self._stats.to_udp_failed += 1
                self._stats.refused += int(refused)

    # -- UDP -> zenoh (the receiver thread)

    def _from_udp(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(_DATAGRAM)
            except TimeoutError:
                continue
            except ConnectionRefusedError:  # an earlier datagram found nobody listening
                with self._lock:
                    self._stats.refused += 1
                continue
            except OSError:  # closed by stop()
                if self._stop.is_set():
                    return
                continue
            self._forward(data)

    def _forward(self, data: bytes) -> None:
        before = self._codec.counters.rejected()
        msgs = self._codec.parse(data)
        with self._lock:
            self._stats.from_udp += 1
            self._stats.rejected += self._codec.counters.rejected() - before
        for m in msgs:
            name = str(m.get_type())
            if name not in FORWARDED:
                with self._lock:
                    self._stats.dropped[name] = self._stats.dropped.get(name, 0) + 1
                continue
            ok = self._put(bytes(m.get_msgbuf()))
            with self._lock:
                if ok:
                    self._stats.forwarded += 1
                else:
                    self._stats.forward_failed += 1

    def _put(self, frame: bytes) -> bool:
        pub = self._pub
        if pub is None:
            return False
        try:
            pub.put(frame, attachment=self._attachment)
        except zenoh.ZError:
            return False
        return True


__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "FORWARDED", "BridgeStats", "UdpBridge",
           "parse_hostport"]
