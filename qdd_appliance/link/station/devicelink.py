"""The operator's side of one device: its cmd publisher, its ack inbox, and the
signing key file the far-end tools read."""

from __future__ import annotations

import contextlib
import queue
import threading
from pathlib import Path

import zenoh

from ...errors import SignatureError
from .. import keys, texts
from ..dialect import qdd as mav2
from ..frames import MavCodec, Message, SigningConfig
from ..outbox import qos_for_key
from ..session import undeclare

#: An operator's MAVLink ids: GCS system 255, MAV_COMP_ID_MISSIONPLANNER.
OPERATOR_SYSTEM_ID = 255
OPERATOR_COMPONENT_ID = mav2.MAV_COMP_ID_MISSIONPLANNER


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


class DeviceLink:
    """The operator's side of one device: the cmd publisher and the ack inbox."""

    def __init__(self, session: zenoh.Session, device: str, tx: MavCodec) -> None:
        k = keys.device_keys(device)
        q = qos_for_key(k.cmd)
        self.device = device
        self.tx = tx  # this device's outgoing stream: its own seq
        self.tx_lock = threading.Lock()
        self.inbox: queue.Queue[bytes] = queue.Queue(4096)
        self.codec = MavCodec(OPERATOR_SYSTEM_ID, OPERATOR_COMPONENT_ID)  # parse only
        self.joiner = texts.TextJoiner()  # long STATUSTEXTs come in chunks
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


__all__ = ["OPERATOR_COMPONENT_ID", "OPERATOR_SYSTEM_ID", "DeviceLink", "load_signing_key"]
