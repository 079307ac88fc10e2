"""STATUSTEXT for the link: one 50-byte text, long texts in chunks, and joined again.

Texts are UTF-8 and never cut inside a character (pymavlink's own ``.text`` is ASCII).
"""

from __future__ import annotations

from .builders import STATUSTEXT_LEN, require, utf8_prefix
from .dialect import qdd as mav2
from .frames import Message


def text_of(msg: Message) -> str:
    """The ``text`` of a STATUSTEXT or QDD_EVENT as UTF-8 (pymavlink's ``.text`` is ASCII)."""
    raw = getattr(msg, "_text_raw", None)
    if isinstance(raw, bytes | bytearray):
        return bytes(raw).split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    return str(getattr(msg, "text", ""))


def statustext(severity: int, text: str) -> mav2.MAVLink_statustext_message:
    """One STATUSTEXT: ``text`` cut to 50 bytes of UTF-8 (never inside a character)."""
    require(severity in range(8), f"severity {severity!r} is not a MAV_SEVERITY")
    return mav2.MAVLink_statustext_message(severity, utf8_prefix(text, STATUSTEXT_LEN), 0, 0)


def statustext_chunks(severity: int, text: str, *, chunk_id: int,
                      max_chunks: int = 8) -> list[mav2.MAVLink_statustext_message]:
    """STATUSTEXTs carrying ``text``: one if it fits 50 bytes, else chunks of it.

    Chunks share ``id = chunk_id`` (1..65535, unique among recent long texts) and
    count ``chunk_seq`` from 0; the last one is shorter than 50 bytes, so its
    padding holds the null that ends the text (an empty chunk is added when the
    text fills the last one). Text beyond ``max_chunks`` (<= 256) is cut.
    """
    require(severity in range(8), f"severity {severity!r} is not a MAV_SEVERITY")
    raw = text.encode("utf-8")
    if len(raw) <= STATUSTEXT_LEN:
        return [mav2.MAVLink_statustext_message(severity, raw, 0, 0)]
    require(1 <= chunk_id <= 0xFFFF, f"chunk_id {chunk_id!r} is not in 1..65535")
    require(1 <= max_chunks <= 256, f"max_chunks {max_chunks!r} is not in 1..256")
    pieces: list[bytes] = []
    rest = text
    while rest and len(pieces) < max_chunks:
        piece = utf8_prefix(rest, STATUSTEXT_LEN)
        if not piece:  # pragma: no cover - a character is at most 4 bytes
            break
        pieces.append(piece)
        rest = rest[len(piece.decode("utf-8")):]
    if len(pieces[-1]) == STATUSTEXT_LEN:
        if len(pieces) < max_chunks:
            pieces.append(b"")
        else:
            pieces[-1] = utf8_prefix(pieces[-1].decode("utf-8"), STATUSTEXT_LEN - 1)
    return [mav2.MAVLink_statustext_message(severity, p, chunk_id, k)
            for k, p in enumerate(pieces)]


class TextJoiner:
    """Whole texts from received STATUSTEXTs (the receiving side of
    :func:`statustext_chunks`). ``id`` 0 is a text of its own; chunks that share a
    non-zero ``id`` from one sender are joined in ``chunk_seq`` order, and the text is
    complete with the chunk shorter than 50 bytes (its padding holds the null). At
    most ``keep`` unfinished texts are held; the oldest is dropped first."""

    def __init__(self, keep: int = 16) -> None:
        self.keep = keep
        self._parts: dict[tuple[int, int, int], dict[int, bytes]] = {}

    def add(self, msg: mav2.MAVLink_statustext_message) -> str | None:
        """The whole text ``msg`` completes, or None while more chunks are due."""
        raw = getattr(msg, "_text_raw", None)
        if not isinstance(raw, bytes | bytearray):
            raw = str(msg.text).encode("utf-8")
        piece = bytes(raw).split(b"\x00", 1)[0]
        chunk_id = int(getattr(msg, "id", 0) or 0)
        if chunk_id == 0:
            return piece.decode("utf-8", errors="replace")
        key = (msg.get_srcSystem(), msg.get_srcComponent(), chunk_id)
        parts = self._parts.pop(key, {})
        parts[int(getattr(msg, "chunk_seq", 0) or 0)] = piece
        if len(piece) >= STATUSTEXT_LEN:  # more to come
            self._parts[key] = parts
            while len(self._parts) > self.keep:
                del self._parts[next(iter(self._parts))]
            return None
        return b"".join(parts[k] for k in sorted(parts)).decode("utf-8", errors="replace")


__all__ = ["STATUSTEXT_LEN", "TextJoiner", "statustext", "statustext_chunks",
           "text_of"]
