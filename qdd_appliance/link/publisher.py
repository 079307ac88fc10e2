"""What the link service sends goes through one :class:`Publisher`: it packs (the
codec's seq and signing, under one lock: two threads send), cuts long texts into
STATUSTEXT chunks, and offers the frames to the :class:`~.outbox.Outbox`.

Telemetry is offered only while the outbox is below ``TELEMETRY_FILL`` of its
capacity, so events and acks find room; telemetry skipped, and events or acks the
outbox refused, are counted (by kind), never waited for.
"""

from __future__ import annotations

import threading

from ..errors import FrameError
from .frames import MavCodec, Message
from .outbox import Outbox
from .texts import statustext_chunks

TELEMETRY_FILL = 0.75  # telemetry is offered only while the outbox is below this fill
#: A long text goes out whole, in up to this many STATUSTEXT chunks (MAVLink's limit).
MAX_TEXT_CHUNKS = 256


class Publisher:
    """Packs with ``codec`` and offers to ``outbox``; ``kind`` is "telemetry" (yields to
    a filling outbox), or what to count a refusal as ("events", "ack")."""

    def __init__(self, codec: MavCodec, outbox: Outbox) -> None:
        self.codec = codec
        self.outbox = outbox
        self.telemetry_skipped = 0
        self.unsent: dict[str, int] = {}
        self._lock = threading.Lock()  # the codec's seq and signing, the chunk ids
        self._chunk_id = 0

    def offer(self, key: str, msg: Message, kind: str) -> bool:
        """Pack and offer ``msg``; True if the outbox took it."""
        if kind == "telemetry" and (
                self.outbox.stats().pending >= TELEMETRY_FILL * self.outbox.capacity):
            self.telemetry_skipped += 1
            return False
        with self._lock:
            try:
                frame = self.codec.pack(msg)
            except FrameError:
                self.unsent["unpackable"] = self.unsent.get("unpackable", 0) + 1
                return False
            if self.outbox.offer(key, frame):
                return True
            if kind != "telemetry":
                self.unsent[kind] = self.unsent.get(kind, 0) + 1
            return False

    def offer_bytes(self, key: str, payload: bytes) -> bool:
        """Offer a payload that is not MAVLink (the arm's JSON), as telemetry: it yields
        to a filling outbox; True if the outbox took it."""
        if self.outbox.stats().pending >= TELEMETRY_FILL * self.outbox.capacity:
            self.telemetry_skipped += 1
            return False
        return self.outbox.offer(key, payload)

    def pack(self, msg: Message) -> bytes | None:
        """``msg`` as a frame of our stream (for a query's reply); None if it cannot be."""
        with self._lock:
            try:
                return self.codec.pack(msg)
            except FrameError:
                self.unsent["unpackable"] = self.unsent.get("unpackable", 0) + 1
                return None

    def statustext(self, key: str, severity: int, text: str, kind: str) -> None:
        """``text`` whole, in as many STATUSTEXT chunks as it needs (one id for all)."""
        with self._lock:
            self._chunk_id = self._chunk_id % 0xFFFF + 1
            chunk_id = self._chunk_id
        for msg in statustext_chunks(severity, text, chunk_id=chunk_id,
                                     max_chunks=MAX_TEXT_CHUNKS):
            self.offer(key, msg, kind)


__all__ = ["MAX_TEXT_CHUNKS", "TELEMETRY_FILL", "Publisher"]
