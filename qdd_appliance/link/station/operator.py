"""The far end of the link: an operator that watches and commands appliances over zenoh.

:class:`Operator` holds one zenoh session (from a
:class:`~qdd_appliance.link.session.LinkConfig`) and, unless ``passive``:

- the liveliness token ``qdd/operator/<name>/presence``;
- a 1 Hz HEARTBEAT (MAV_TYPE_GCS) on ``qdd/<dev>/cmd`` of every device it has
  attached to (:meth:`Operator.attach`; commanding a device attaches it), which
  the appliance's link-loss policy watches.

Requests, one at a time per device (a lock), each answered on ``qdd/<dev>/ack``:

- :meth:`Operator.send_command`: COMMAND_LONG with a fresh random request id
  (param5) and an expiry (params 6, 7; fixed at the first copy, so a retry never
  lives longer); re-sent with ``confirmation`` + 1 until a final COMMAND_ACK for
  that request id (ACCEPTED, DENIED, FAILED, UNSUPPORTED, TEMPORARILY_REJECTED,
  CANCELLED) or the retries run out. IN_PROGRESS means keep waiting: it restarts
  the wait without a re-send. The appliance answers a repeat with its first
  result and does not execute it twice; the STATUSTEXT that explains a refusal
  (it names ``#<request id>``) is collected into :attr:`CommandResult.text`.
- :meth:`Operator.param_list`: PARAM_REQUEST_LIST, collecting PARAM_VALUE by
  index, then PARAM_REQUEST_READ for each index still missing;
  :meth:`Operator.param_get`; :meth:`Operator.param_set`: PARAM_SET, waiting for
  the PARAM_VALUE echo (a refusal echoes the old value) and the STATUSTEXT.

Commands, parameter requests and heartbeats are signed when a
:class:`SigningConfig` is given, with each device's own key
(:meth:`SigningConfig.for_device`: the shared secret, the device name and the
appliance's system id ``device_system_id``, 1 unless its ``link.system_id`` says
otherwise); two processes that share MAVLink ids must sign with different link ids,
or the appliance takes one's frames for replays of the other's. Time is injected:
``clock`` (Unix s: expiry, signing), ``monotonic`` (waits).
:meth:`Operator.monitor` returns a :class:`~qdd_appliance.link.station.monitor.Monitor`.
"""

from __future__ import annotations

import contextlib
import math
import queue
import random
import re
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType

import zenoh

from ...errors import LinkError, SignatureError
from .. import frames, keys
from ..dialect import qdd as mav2
from ..frames import MavCodec, Message, SigningConfig
from ..outbox import qos_for_key
from ..session import LinkConfig, close_session, matching, open_session, undeclare
from .monitor import Monitor
from .requests import (
    FINAL_RESULTS,
    CommandResult,
    NoReply,
    ParamSetResult,
    ParamValue,
    UnknownParam,
    command_params,
    float32,
    param_id,
    pick_texts,
    unknown_param_text,
)

#: An operator's MAVLink ids: GCS system 255, MAV_COMP_ID_MISSIONPLANNER.
OPERATOR_SYSTEM_ID = 255
OPERATOR_COMPONENT_ID = mav2.MAV_COMP_ID_MISSIONPLANNER
HEARTBEAT_PERIOD_S = 1.0
#: After a refusal, wait this long for the STATUSTEXT that says why.
REASON_GRACE_S = 0.3

def load_signing_key(path: str | Path, *, link_id: int = 0) -> SigningConfig:
    """A signing key from a file: 32 raw bytes, or 64 hex digits (whitespace ignored)."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise SignatureError(f"cannot read the signing key {path}: {exc}") from exc
    text = b"".join(raw.split())
    if len(text) == 64:
        with contextlib.suppress(UnicodeDecodeError, ValueError):
            raw = bytes.fromhex(text.decode("ascii"))
    if len(raw) != 32:
        raise SignatureError(f"{path}: a signing key is 32 bytes or 64 hex digits, "
                             f"not {len(raw)} bytes")
    return SigningConfig(raw, link_id=link_id)


class _DeviceLink:
    """The operator's side of one device: the cmd publisher and the ack inbox."""

    def __init__(self, session: zenoh.Session, device: str, tx: MavCodec) -> None:
        k = keys.device_keys(device)
        q = qos_for_key(k.cmd)
        self.device = device
        self.tx = tx  # this device's outgoing stream: its own seq
        self.tx_lock = threading.Lock()
        self.inbox: queue.Queue[bytes] = queue.Queue(4096)
        self.codec = MavCodec(OPERATOR_SYSTEM_ID, OPERATOR_COMPONENT_ID)  # parse only
        self.joiner = frames.TextJoiner()  # long STATUSTEXTs come in chunks
        self.request_lock = threading.Lock()
        self.target = (0, 0)  # broadcast until the appliance's ids are seen
        self.publisher = session.declare_publisher(
            k.cmd, encoding=zenoh.Encoding(keys.MAVLINK_ENCODING),
            congestion_control=q.congestion_control, priority=q.priority, express=q.express)
        self.subscriber = session.declare_subscriber(k.ack, self._on_ack)

    def _on_ack(self, sample: zenoh.Sample) -> None:  # a zenoh thread: queue only
        with contextlib.suppress(queue.Full):
            self.inbox.put_nowait(sample.payload.to_bytes())

    def drain(self) -> None:
        """Forget replies left over from earlier requests."""
        with contextlib.suppress(queue.Empty):
            while True:
                self.inbox.get_nowait()

    def next(self, timeout: float) -> list[Message]:
        """The messages of the next reply frame, or [] after ``timeout``."""
        try:
            payload = self.inbox.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return []
        msgs = self.codec.parse(payload)
        for m in msgs:
            self.target = (m.get_srcSystem(), m.get_srcComponent())
        return msgs

    def text(self, m: Message, texts: list[str]) -> bool:
        """Collect ``m`` into ``texts`` if it is (the last chunk of) a STATUSTEXT; True
        when a whole text was added."""
        if not isinstance(m, mav2.MAVLink_statustext_message):
            return False
        whole = self.joiner.add(m)
        if whole is not None:
            texts.append(whole)
        return whole is not None

    def close(self) -> None:
        undeclare(self.subscriber)
        undeclare(self.publisher)


class Operator:
    """One operator: a zenoh session, presence, heartbeats, commands and parameters."""

    def __init__(self, link: LinkConfig, *, name: str = "operator",
                 system_id: int = OPERATOR_SYSTEM_ID,
                 component_id: int = OPERATOR_COMPONENT_ID,
                 signing: SigningConfig | None = None, passive: bool = False,
                 clock: Callable[[], float] = time.time,
                 monotonic: Callable[[], float] = time.monotonic,
                 heartbeat_period_s: float = HEARTBEAT_PERIOD_S,
                 request_ids: Callable[[], int] | None = None,
                 device_system_id: int = 1) -> None:
        keys.validate_chunk(name, key="link.operator")
        self.name = name
        self.passive = passive
        self._clock = clock
        self._monotonic = monotonic
        self._period = heartbeat_period_s
        self._request_ids = request_ids or (lambda: random.randint(1, (1 << 24) - 1))
        self._ids = (system_id, component_id)
        #: every frame names us (zenoh attachment): the appliance counts an operator
        #: present only while its token exists and its own heartbeats arrive
        self._attachment = name.encode()
        self._signing = signing
        self._device_system_id = device_system_id
        self._links: dict[str, _DeviceLink] = {}
        self._links_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._param_types: dict[tuple[str, str], int] = {}
        self.session = open_session(link)
        self._token: zenoh.LivelinessToken | None = None
        if not passive:
            try:
                self._token = self.session.liveliness().declare_token(
                    keys.operator_presence(name))
            except zenoh.ZError as exc:
                close_session(self.session)
                raise LinkError(f"cannot declare the presence of {name!r}: {exc}") from exc

    # -- lifetime

    def __enter__(self) -> Operator:
        return self

    def __exit__(self, exc_type: type[BaseException] | None,
                 exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Stop the heartbeats, undeclare everything, close the session."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        with self._links_lock:
            links, self._links = list(self._links.values()), {}
        for dl in links:
            dl.close()
        undeclare(self._token)
        self._token = None
        close_session(self.session)

    # -- devices and heartbeats

    def attach(self, device: str) -> None:
        """Start sending this device heartbeats (unless passive) and take its replies."""
        self._link(device)

    def _link(self, device: str) -> _DeviceLink:
        with self._links_lock:
            dl = self._links.get(device)
            if dl is None:
                try:
                    signing = None if self._signing is None else \
                        self._signing.for_device(device, self._device_system_id)
                    tx = MavCodec(*self._ids, signing=signing,
                                  clock=self._clock if signing is not None else None)
                    dl = self._links[device] = _DeviceLink(self.session, device, tx)
                except zenoh.ZError as exc:
                    raise LinkError(f"cannot declare the keys of {device!r}: {exc}") from exc
                if not self.passive and self._thread is None:
                    self._thread = threading.Thread(target=self._beat, daemon=True,
                                                    name=f"qdd-operator-{self.name}")
                    self._thread.start()
            return dl

    def wait_for(self, device: str, timeout: float) -> bool:
        """True once the appliance's command subscriber is visible (within ``timeout``)."""
        dl = self._link(device)
        deadline = self._monotonic() + timeout
        while not matching(dl.publisher):
            if self._monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def send_heartbeats(self) -> int:
        """One HEARTBEAT (MAV_TYPE_GCS) to every attached device; how many were sent."""
        msg = mav2.MAVLink_heartbeat_message(
            type=mav2.MAV_TYPE_GCS, autopilot=mav2.MAV_AUTOPILOT_INVALID, base_mode=0,
            custom_mode=0, system_status=mav2.MAV_STATE_ACTIVE, mavlink_version=3)
        with self._links_lock:
            links = list(self._links.values())
        for dl in links:
            self._send(dl, msg)
        return len(links)

    def _beat(self) -> None:
        next_t = self._monotonic()
        while not self._stop.is_set():
            with contextlib.suppress(LinkError):
                self.send_heartbeats()
            next_t += self._period
            self._stop.wait(max(0.0, next_t - self._monotonic()))

    def _send(self, dl: _DeviceLink, msg: Message) -> None:
        with dl.tx_lock:
            frame = dl.tx.pack(msg)
            try:
                dl.publisher.put(frame, attachment=self._attachment)
            except zenoh.ZError as exc:
                raise LinkError(f"cannot send {msg.get_type()} to {dl.device}: {exc}") from exc

    # -- monitoring

    def monitor(self, devices: Sequence[str] = (), *, history: bool = True,
                acks: bool = False) -> Monitor:
        """Decoded telemetry and events of ``devices`` (empty: all), with event history."""
        return Monitor(self.session, devices, history=history, acks=acks,
                       monotonic=self._monotonic)

    # -- commands

    def send_command(self, device: str, name: str, value: float | str | None = None, *,
                     expiry_s: float = 10.0, retries: int = 3,
                     timeout: float = 1.0) -> CommandResult:
        """Send a command and wait for its final ack (see the module); never raises on a
        refusal or a missing ack: look at :attr:`CommandResult.result`."""
        command, params = command_params(name, value)
        if not (math.isfinite(expiry_s) and expiry_s > 0):
            raise LinkError(f"expiry {expiry_s!r} s must be a positive number")
        dl = self._link(device)
        with dl.request_lock:
            self.wait_for(device, timeout)  # the first copy is lost if nobody listens yet
            dl.drain()
            rid = self._request_ids()
            expires_at = self._clock() + expiry_s
            return self._exchange(dl, name, command, params, rid, expires_at,
                                  retries=retries, timeout=timeout)

    def _exchange(self, dl: _DeviceLink, name: str, command: int, params: list[float],
                  rid: int, expires_at: float, *, retries: int,
                  timeout: float) -> CommandResult:
        texts: list[str] = []
        t0 = self._monotonic()
        in_progress = False
        attempts = 0
        for attempt in range(max(0, retries) + 1):
            msg = frames.command_long(command, target_system=dl.target[0],
                                      target_component=dl.target[1], expires_at=expires_at,
                                      request_id=rid, params=params,
                                      confirmation=min(attempt, 255))
            self._send(dl, msg)
            attempts += 1
            deadline = self._monotonic() + timeout
            while (rest := deadline - self._monotonic()) > 0:
                for m in dl.next(rest):
                    ack = self._ack_of(dl, m, command, rid, texts)
                    if ack is None:
                        continue
                    if ack.result in FINAL_RESULTS:
                        rtt = self._monotonic() - t0
                        if ack.result != mav2.MAV_RESULT_ACCEPTED:
                            self._await_text(dl, rid, texts)
                        return CommandResult(dl.device, name, command, rid, ack.result,
                                             ack.progress, pick_texts(texts, rid), attempts, rtt,
                                             in_progress)
                    in_progress = True  # IN_PROGRESS: the final ack follows; wait anew
                    deadline = self._monotonic() + timeout
        return CommandResult(dl.device, name, command, rid, None, 0, pick_texts(texts, rid),
                             attempts, math.nan, in_progress)

    @staticmethod
    def _ack_of(dl: _DeviceLink, m: Message, command: int, rid: int,
                texts: list[str]) -> mav2.MAVLink_command_ack_message | None:
        if dl.text(m, texts) or not isinstance(m, mav2.MAVLink_command_ack_message):
            return None
        return m if m.command == command and m.result_param2 == rid else None

    def _await_text(self, dl: _DeviceLink, rid: int, texts: list[str]) -> None:
        deadline = self._monotonic() + REASON_GRACE_S
        while not any(re.search(rf"#{rid}\b", t) for t in texts):
            rest = deadline - self._monotonic()
            if rest <= 0:
                return
            for m in dl.next(rest):
                dl.text(m, texts)

    # -- parameters

    def param_list(self, device: str, *, timeout: float = 1.0,
                   retries: int = 3) -> list[ParamValue]:
        """Every parameter, by index; missing ones are asked for one by one.

        ``timeout`` is the quiet time that ends a round. NoReply if none came or some
        are still missing after ``retries`` rounds.
        """
        dl = self._link(device)
        got: dict[int, ParamValue] = {}
        count: int | None = None
        with dl.request_lock:
            self.wait_for(device, timeout)
            dl.drain()
            for round_no in range(max(0, retries) + 1):
                if count is None:
                    self._send(dl, mav2.MAVLink_param_request_list_message(*dl.target))
                else:
                    for i in sorted(set(range(count)) - set(got)):
                        self._send(dl, mav2.MAVLink_param_request_read_message(
                            *dl.target, b"", i))
                count = self._collect(dl, got, count, timeout)
                if count is not None and len(got) >= count:
                    return [got[i] for i in sorted(got)]
                if round_no == retries:
                    break
        if count is None:
            raise NoReply(f"{device}: no PARAM_VALUE after {retries + 1} requests")
        missing = sorted(set(range(count)) - set(got))
        raise NoReply(f"{device}: parameters {missing} of {count} never arrived")

    def _collect(self, dl: _DeviceLink, got: dict[int, ParamValue], count: int | None,
                 quiet_s: float) -> int | None:
        """Gather PARAM_VALUEs until all are in or none came for ``quiet_s``."""
        deadline = self._monotonic() + quiet_s
        while (rest := deadline - self._monotonic()) > 0:
            for m in dl.next(rest):
                if not isinstance(m, mav2.MAVLink_param_value_message):
                    continue
                p = self._param_of(dl.device, m)
                count = p.count
                if 0 <= p.index < p.count:
                    got[p.index] = p
                deadline = self._monotonic() + quiet_s
            if count is not None and len(got) >= count:
                break
        return count

    def _param_of(self, device: str, m: mav2.MAVLink_param_value_message) -> ParamValue:
        p = ParamValue(str(m.param_id), float(m.param_value), int(m.param_type),
                       int(m.param_index), int(m.param_count))
        self._param_types[(device, p.name)] = p.type
        return p

    def param_get(self, device: str, name: str, *, timeout: float = 1.0,
                  retries: int = 3) -> ParamValue:
        """One parameter by name; UnknownParam if the appliance says it has none by that
        name, NoReply if it does not answer."""
        pid = param_id(name)
        dl = self._link(device)
        texts: list[str] = []
        with dl.request_lock:
            self.wait_for(device, timeout)
            dl.drain()
            for _ in range(max(0, retries) + 1):
                self._send(dl, mav2.MAVLink_param_request_read_message(*dl.target, pid, -1))
                got = self._await_value(dl, name, timeout, texts)
                if got is not None:
                    return got
                self._raise_unknown(device, name, texts)
        why = f": {texts[-1]}" if texts else ""
        raise NoReply(f"{device}: no PARAM_VALUE for {name}{why}")

    def param_set(self, device: str, name: str, value: float, *,
                  param_type: int | None = None, timeout: float = 1.0,
                  retries: int = 3) -> ParamSetResult:
        """Set a parameter and wait for its PARAM_VALUE echo (C-cast value encoding).

        The type is the one the appliance reported (a get is made first if it is not
        known yet). A refusal echoes the old value; its STATUSTEXT is in ``text``.
        """
        if not math.isfinite(value):
            raise LinkError(f"{name}: {value!r} is not a finite number")
        ptype = param_type if param_type is not None else \
            self._param_types.get((device, name))
        if ptype is None:
            ptype = self.param_get(device, name, timeout=timeout, retries=retries).type
        pid = param_id(name)
        dl = self._link(device)
        texts: list[str] = []
        with dl.request_lock:
            dl.drain()
            for attempt in range(max(0, retries) + 1):
                self._send(dl, mav2.MAVLink_param_set_message(*dl.target, pid, float(value),
                                                              ptype))
                got = self._await_value(dl, name, timeout, texts)
                if got is None:
                    self._raise_unknown(device, name, texts)
                    continue
                accepted = got.value == float32(value)
                if not accepted:
                    self._await_any_text(dl, texts)
                return ParamSetResult(name, value, got.value, accepted,
                                      "; ".join(texts), attempt + 1)
        raise NoReply(f"{device}: no PARAM_VALUE echo for {name} after {retries + 1} sets")

    @staticmethod
    def _raise_unknown(device: str, name: str, texts: list[str]) -> None:
        why = unknown_param_text(texts, name)
        if why is not None:
            raise UnknownParam(f"{device}: {why}")

    def _await_value(self, dl: _DeviceLink, name: str, timeout: float,
                     texts: list[str]) -> ParamValue | None:
        """The PARAM_VALUE for ``name``; None after ``timeout``, or as soon as the
        appliance says it has no such parameter."""
        deadline = self._monotonic() + timeout
        while (rest := deadline - self._monotonic()) > 0:
            for m in dl.next(rest):
                if dl.text(m, texts):
                    if unknown_param_text(texts, name) is not None:
                        return None
                    continue
                if isinstance(m, mav2.MAVLink_param_value_message) and \
                        str(m.param_id) == name:
                    return self._param_of(dl.device, m)
        return None

    def _await_any_text(self, dl: _DeviceLink, texts: list[str]) -> None:
        deadline = self._monotonic() + REASON_GRACE_S
        while not texts and (rest := deadline - self._monotonic()) > 0:
            for m in dl.next(rest):
                dl.text(m, texts)


__all__ = ["OPERATOR_COMPONENT_ID", "OPERATOR_SYSTEM_ID", "Operator", "load_signing_key"]
