"""MAVLink 2 frames for the remote link: the codec (framing, CRC, signing, counters).

Pure code over bytes; time is passed in, nothing here opens a socket or reads a
clock of its own.

- :class:`MavCodec` packs messages (advancing the 8-bit ``seq`` of its one
  sender) and parses received bytes into messages. ``parse`` never raises: every
  frame it drops is counted by reason in :class:`LinkCounters`.
- MAVLink 2 signing (:class:`SigningConfig`): outgoing frames are signed with
  the link id and a timestamp from the injected wall clock (10 us units since
  2015-01-01 UTC); incoming frames must be signed with the same key, not be
  older than ``max_age_s`` against that clock, and carry a timestamp newer than
  the last accepted one of their ``(sysid, compid, link id)`` stream. The key on
  the wire is the device's own (:func:`device_key`: the shared secret, the device
  name and the appliance's system id), so a frame signed for one device is a bad
  signature at any other; the stream table can be saved and restored
  (:meth:`MavCodec.streams`, :meth:`MavCodec.restore_streams`) so that a restart
  does not forget it.
- The builders of the messages are in :mod:`.builders` (HEARTBEAT, COMMAND_ACK,
  COMMAND_LONG with its expiry, QDD_EVENT, the high-latency summaries) and
  :mod:`.texts` (STATUSTEXT, split into chunks and joined again).

What pymavlink does here, and what this module adds: pymavlink (the generated
``dialect.qdd``) packs, computes CRCs, signs outgoing frames and decodes
payloads. Framing of a received buffer is done here, so that garbage before a
frame cannot swallow it and every rejection has a counted reason; the CRC is
checked here too, because the generated module skips it when ``MAV_IGNORE_CRC``
is set in the environment. Incoming signatures are checked here before
pymavlink sees the frame, because pymavlink's ``check_signature`` records a
stream's timestamp *before* it checks the signature (a forged frame with a
future timestamp would lock the real sender out), checks the one-minute age
only for a stream it has not seen, measures that age against its own outgoing
counter rather than a clock, and compares signatures in variable time.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, fields

from ..config.link import DEFAULT_MAX_AGE_S, SigningConfig, device_key
from ..errors import FrameError, SignatureError
from .dialect import qdd as mav2

Message = mav2.MAVLink_message

#: 2015-01-01T00:00:00Z as Unix time: the MAVLink signing epoch.
SIGNING_EPOCH_UNIX = 1_420_070_400
#: Signing timestamps count 10 us.
SIGNING_TICKS_PER_S = 100_000

_MAGIC_V2 = 0xFD
_HEADER_LEN = 10
_CRC_LEN = 2
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01


# -- time ---------------------------------------------------------------------------------

def signing_timestamp(unix_s: float) -> int:
    """A MAVLink signing timestamp (10 us units since 2015-01-01 UTC) for a Unix time."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX) * SIGNING_TICKS_PER_S))


def boot_ms(t_s: float) -> int:
    """A ``time_boot_ms`` field for ``t_s`` seconds since start (wraps at 2^32, as MAVLink's)."""
    return int(t_s * 1000.0) % (1 << 32) if math.isfinite(t_s) and t_s > 0 else 0


def boot_us(t_s: float) -> int:
    """A ``time_boot_us`` field (uint64) for ``t_s`` seconds since start."""
    return int(t_s * 1e6) % (1 << 64) if math.isfinite(t_s) and t_s > 0 else 0


# -- signing and counters -------------------------------------------------------------------

@dataclass(slots=True)
class LinkCounters:
    """What the codec sent and accepted, and every frame it dropped, by reason.

    After a bad candidate frame the parser searches byte by byte for the next
    frame; candidates that fail during that search count as ``garbage_bytes``
    only, so one corrupted frame counts once.
    """

    sent: int = 0
    accepted: int = 0
    garbage_bytes: int = 0  # bytes outside any frame (MAVLink 1 frames included)
    truncated: int = 0  # a frame cut short by the end of the buffer
    bad_flags: int = 0  # incompat flags other than "signed"
    bad_crc: int = 0
    unknown: int = 0  # a message id not in the dialect (its CRC cannot be checked)
    malformed: int = 0  # CRC good, but the payload does not decode
    unsigned: int = 0  # not signed while a key is set
    bad_signature: int = 0
    too_old: int = 0  # signed more than max_age_s before our clock
    replayed: int = 0  # timestamp not newer than the stream's last
    lost: int = 0  # gaps in the senders' 8-bit seq (frames never seen)

    def rejected(self) -> int:
        """Frames dropped for any reason (garbage bytes and losses not included)."""
        skip = {"sent", "accepted", "garbage_bytes", "lost"}
        return sum(getattr(self, f.name) for f in fields(self) if f.name not in skip)


# -- the codec ----------------------------------------------------------------------------

class MavCodec:
    """Packs and parses MAVLink 2 frames for one sender (``src_system``, ``src_component``).

    ``clock`` returns Unix time in seconds (a wall clock: signing timestamps are
    absolute); it is needed, and only read, when ``signing`` is set.
    """

    def __init__(self, src_system: int, src_component: int, *,
                 signing: SigningConfig | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        if not (1 <= src_system <= 255 and 1 <= src_component <= 255):
            raise FrameError(f"source {src_system}/{src_component}: system and component "
                             "ids must be in 1..255")
        if signing is not None and clock is None:
            raise SignatureError("signing needs a clock (Unix time in seconds)")
        self.mav = mav2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self.counters = LinkCounters()
        self._signing = signing
        self._clock = clock
        self._stream_ts: dict[tuple[int, int, int], int] = {}
        self._floor = -1  # signed frames at or before this timestamp are refused
        #: counts accepted signed frames: the stream table changed when it moved
        self.stream_changes = 0
        self._last_seq: dict[tuple[int, int], int] = {}
        if signing is not None:
            self.mav.signing.secret_key = signing.secret_key
            self.mav.signing.link_id = signing.link_id
            self.mav.signing.sign_outgoing = True

    @property
    def signing(self) -> SigningConfig | None:
        return self._signing

    def streams(self) -> dict[tuple[int, int, int], int]:
        """The last accepted timestamp of every signed stream not yet past ``max_age_s``
        (older ones are refused as too old anyway)."""
        if self._signing is None or self._clock is None:
            return {}
        oldest = signing_timestamp(self._clock()) - int(
            self._signing.max_age_s * SIGNING_TICKS_PER_S)
        return {k: ts for k, ts in self._stream_ts.items() if ts >= oldest}

    def restore_streams(self, streams: dict[tuple[int, int, int], int]) -> None:
        """Take back a saved stream table (each stream keeps the newer timestamp)."""
        for k, ts in streams.items():
            self._stream_ts[k] = max(ts, self._stream_ts.get(k, -1))

    def refuse_signed_before(self, unix_s: float) -> None:
        """Refuse, as replays, frames signed at or before ``unix_s`` on every stream
        (after a restart whose saved stream table was lost)."""
        self._floor = max(self._floor, signing_timestamp(unix_s))

    def pack(self, msg: Message) -> bytes:
        """The frame for ``msg``; advances this sender's ``seq`` (pymavlink's ``pack`` does not)."""
        if self._signing is not None:
            self._advance_signing_clock()
        try:
            frame = msg.pack(self.mav)
        except (struct.error, TypeError, ValueError, OverflowError) as exc:
            raise FrameError(f"cannot pack {msg.get_type()}: {exc}") from exc
        self.mav.seq = (self.mav.seq + 1) % 256
        self.counters.sent += 1
        return frame

    def parse(self, data: bytes, *, give_up_after: int | None = None) -> list[Message]:
        """The messages in ``data`` (one datagram: a partial frame at its end is dropped).

        Never raises: dropped frames are counted in :attr:`counters`. ``give_up_after``:
        after that many bad candidate frames the rest of ``data`` is counted as garbage
        unread (a payload of 0xFD bytes would otherwise be a candidate at every byte).
        """
        out: list[Message] = []
        buf = bytes(data)
        i, n = 0, len(buf)
        recovering = False  # searching for a frame after a bad candidate
        bad = 0
        while i < n:
            start = buf.find(_MAGIC_V2, i)
            if start < 0:
                self.counters.garbage_bytes += n - i
                break
            self.counters.garbage_bytes += start - i
            i = start
            length, reason = self._frame_at(buf, i)
            if reason is None:
                msg = self._accept(buf[i:i + length])
                if msg is not None:
                    out.append(msg)
                i += length
                recovering = False
                continue
            if recovering:
                self.counters.garbage_bytes += 1
            else:
                setattr(self.counters, reason, getattr(self.counters, reason) + 1)
                recovering = True
            i += 1
            bad += 1
            if give_up_after is not None and bad >= give_up_after:
                self.counters.garbage_bytes += n - i
                break
        return out

    # -- parsing internals

    def _frame_at(self, buf: bytes, i: int) -> tuple[int, str | None]:
        """The length of a CRC-valid frame at ``i``, or a rejection reason."""
        if len(buf) - i < _HEADER_LEN:
            return 0, "truncated"
        plen, iflags = buf[i + 1], buf[i + 2]
        if iflags & ~_IFLAG_SIGNED:
            return 0, "bad_flags"
        length = _HEADER_LEN + plen + _CRC_LEN + (_SIGNATURE_LEN if iflags else 0)
        if len(buf) - i < length:
            return 0, "truncated"
        msgid = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
        msgtype = mav2.mavlink_map.get(msgid)
        if msgtype is None:
            return 0, "unknown"
        end = i + _HEADER_LEN + plen
        crc = mav2.x25crc(buf[i + 1:end] + bytes((msgtype.crc_extra,)))
        if crc.crc != buf[end] | buf[end + 1] << 8:
            return 0, "bad_crc"
        return length, None

    def _accept(self, frame: bytes) -> Message | None:
        """Check a CRC-valid frame's signature, then decode it; None (counted) if refused."""
        sysid, compid = frame[5], frame[6]
        if self._signing is not None:
            reason = self._check_signature(frame, sysid, compid)
            if reason is not None:
                setattr(self.counters, reason, getattr(self.counters, reason) + 1)
                return None
        try:
            msg = self.mav.decode(bytearray(frame))
        except Exception:  # a trust boundary: pymavlink may raise anything on odd payloads
            self.counters.malformed += 1
            return None
        self._count_seq(sysid, compid, frame[4])
        self.counters.accepted += 1
        return msg

    def _check_signature(self, frame: bytes, sysid: int, compid: int) -> str | None:
        assert self._signing is not None and self._clock is not None
        if not frame[2] & _IFLAG_SIGNED:
            return "unsigned"
        key = self._signing.secret_key
        expected = hashlib.sha256(key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            return "bad_signature"
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        now = signing_timestamp(self._clock())
        if ts < now - int(self._signing.max_age_s * SIGNING_TICKS_PER_S):
            return "too_old"
        stream = (sysid, compid, link_id)
        last = self._stream_ts.get(stream)
        if (last is not None and ts <= last) or ts <= self._floor:
            return "replayed"
        self._stream_ts[stream] = ts
        self.stream_changes += 1
        # pymavlink re-checks in decode() against its own stream table, which only
        # ever sees frames accepted here; keep its "new stream" reference at our clock.
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, now)
        return None

    def _count_seq(self, sysid: int, compid: int, seq: int) -> None:
        last = self._last_seq.get((sysid, compid))
        if last is not None:
            self.counters.lost += (seq - last - 1) % 256
        self._last_seq[(sysid, compid)] = seq

    def _advance_signing_clock(self) -> None:
        """Sign with our clock, but never go back (pymavlink adds 1 per signed frame)."""
        assert self._clock is not None
        now = signing_timestamp(self._clock())
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, now)


__all__ = [
    "DEFAULT_MAX_AGE_S", "SIGNING_EPOCH_UNIX", "LinkCounters", "MavCodec", "Message",
    "SigningConfig", "boot_ms", "boot_us", "device_key", "signing_timestamp",
]
