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
- :meth:`Operator.send_profile`: a force profile as QDD_FORCE_PROFILE_ITEMs under a
  fresh random profile id (:mod:`~qdd_appliance.link.profilewire`), then
  MAV_CMD_QDD_PLAY_PROFILE with their CRC, as :meth:`~Operator.send_command` (retries
  re-send the PLAY only: the items stay with the appliance until a PLAY uses them);
  :meth:`Operator.upload_profile` sends items as given (a script's own, or a test's);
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
import dataclasses
import math
import random
import re
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from types import TracebackType

import zenoh

from ...control.forceprofile import ForceProfile
from ...errors import FrameError, LinkError
from .. import builders, keys, profilewire
from ..dialect import qdd as mav2
from ..frames import MavCodec, Message, SigningConfig
from ..session import LinkConfig, close_session, matching, open_session, undeclare
from .devicelink import OPERATOR_COMPONENT_ID, OPERATOR_SYSTEM_ID, DeviceLink
from .monitor import Monitor
from .paramclient import REASON_GRACE_S, ParamClient
from .requests import (
    FINAL_RESULTS,
    PROFILE_ACTION,
    CommandResult,
    ParamSetResult,
    ParamValue,
    command_params,
    pick_texts,
)

HEARTBEAT_PERIOD_S = 1.0
#: How long (wall s) a monitor's event-log query waits, by link profile.
QUERY_TIMEOUT_S = {"normal": 2.0, "high-latency": 60.0}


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
        self._links: dict[str, DeviceLink] = {}
        self._links_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._params = ParamClient(self._link, self._send, self.wait_for, monotonic)
        self._profile = link.profile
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

    def _link(self, device: str) -> DeviceLink:
        with self._links_lock:
            dl = self._links.get(device)
            if dl is None:
                try:
                    signing = None if self._signing is None else \
                        self._signing.for_device(device, self._device_system_id)
                    tx = MavCodec(*self._ids, signing=signing,
                                  clock=self._clock if signing is not None else None)
                    dl = self._links[device] = DeviceLink(self.session, device, tx)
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

    def _send(self, dl: DeviceLink, msg: Message) -> None:
        with dl.tx_lock:
            frame = dl.tx.pack(msg)
            try:
                dl.publisher.put(frame, attachment=self._attachment)
            except zenoh.ZError as exc:
                raise LinkError(f"cannot send {msg.get_type()} to {dl.device}: {exc}") from exc

    # -- monitoring

    def monitor(self, devices: Sequence[str] = (), *, history: bool = True,
                acks: bool = False, since: Mapping[str, int] | int | None = None,
                say: Callable[[str], None] = lambda _: None) -> Monitor:
        """Decoded telemetry and events of ``devices`` (empty: all), with event history
        and the events missed while away (:class:`Monitor`)."""
        return Monitor(self.session, devices, history=history, acks=acks,
                       monotonic=self._monotonic, since=since, say=say,
                       query_timeout_s=QUERY_TIMEOUT_S[self._profile])

    # -- commands

    def send_command(self, device: str, name: str, value: float | str | None = None, *,
                     expiry_s: float = 10.0, retries: int = 3,
                     timeout: float = 1.0, not_before: float | None = None) -> CommandResult:
        """Send a command and wait for its final ack (see the module); never raises on a
        refusal or a missing ack: look at :attr:`CommandResult.result`. ``not_before``
        (Unix s) time-tags it: the appliance holds it until then (IN_PROGRESS), and a
        newer one of its kind supersedes it."""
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
                                  retries=retries, timeout=timeout, not_before=not_before)

    def send_profile(self, device: str, profile: ForceProfile, *, expiry_s: float = 10.0,
                     retries: int = 3, timeout: float = 1.0,
                     not_before: float | None = None) -> CommandResult:
        """Upload ``profile`` and play it (see the module); the appliance's verdict, with
        its reason, as for :meth:`send_command`. LinkError if the profile cannot go on
        the wire (more than 32 segments)."""
        dl = self._link(device)
        pid = self._request_ids() % profilewire.MAX_PROFILE_ID + 1
        try:
            items = profilewire.encode(profile, pid, target_system=dl.target[0],
                                       target_component=dl.target[1])
        except FrameError as exc:
            raise LinkError(f"profile {profile.name or '(unnamed)'}: {exc.message}") from exc
        return self.upload_profile(device, items, pid, profilewire.items_crc(items),
                                   expiry_s=expiry_s, retries=retries, timeout=timeout,
                                   not_before=not_before)

    def upload_profile(self, device: str, items: Sequence[profilewire.Item], profile_id: int,
                       crc: int, *, expiry_s: float = 10.0, retries: int = 3,
                       timeout: float = 1.0, not_before: float | None = None
                       ) -> CommandResult:
        """Send ``items`` as they are, then PLAY_PROFILE ``profile_id`` with ``crc``, and
        wait for its final ack."""
        if not (math.isfinite(expiry_s) and expiry_s > 0):
            raise LinkError(f"expiry {expiry_s!r} s must be a positive number")
        dl = self._link(device)
        with dl.request_lock:
            self.wait_for(device, timeout)
            dl.drain()
            for item in items:
                self._send(dl, item)
            res = self._exchange(dl, PROFILE_ACTION, mav2.MAV_CMD_QDD_PLAY_PROFILE,
                                 [float(profile_id), float(crc)], self._request_ids(),
                                 self._clock() + expiry_s, retries=retries,
                                 timeout=timeout, not_before=not_before)
        return dataclasses.replace(res, profile_id=profile_id)

    def _exchange(self, dl: DeviceLink, name: str, command: int, params: list[float],
                  rid: int, expires_at: float, *, retries: int, timeout: float,
                  not_before: float | None = None) -> CommandResult:
        texts: list[str] = []
        t0 = self._monotonic()
        in_progress = False
        attempts = 0
        for attempt in range(max(0, retries) + 1):
            msg = builders.command_long(command, target_system=dl.target[0],
                                        target_component=dl.target[1],
                                        expires_at=expires_at, request_id=rid,
                                        params=params, confirmation=min(attempt, 255),
                                        not_before=not_before)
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
    def _ack_of(dl: DeviceLink, m: Message, command: int, rid: int,
                texts: list[str]) -> mav2.MAVLink_command_ack_message | None:
        if dl.text(m, texts) or not isinstance(m, mav2.MAVLink_command_ack_message):
            return None
        return m if m.command == command and m.result_param2 == rid else None

    def _await_text(self, dl: DeviceLink, rid: int, texts: list[str]) -> None:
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
        return self._params.list_params(device, timeout=timeout, retries=retries)

    def param_get(self, device: str, name: str, *, timeout: float = 1.0,
                  retries: int = 3) -> ParamValue:
        """One parameter by name; UnknownParam if the appliance says it has none by that
        name, NoReply if it does not answer."""
        return self._params.get_param(device, name, timeout=timeout, retries=retries)

    def param_set(self, device: str, name: str, value: float, *,
                  param_type: int | None = None, timeout: float = 1.0,
                  retries: int = 3) -> ParamSetResult:
        """Set a parameter and wait for its PARAM_VALUE echo (C-cast value encoding).

        The type is the one the appliance reported (a get is made first if it is not
        known yet). A refusal echoes the old value; its STATUSTEXT is in ``text``.
        """
        return self._params.set_param(device, name, value, param_type=param_type,
                                timeout=timeout, retries=retries)


__all__ = ["HEARTBEAT_PERIOD_S", "Operator"]
