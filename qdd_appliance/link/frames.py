"""MAVLink 2 frames for the remote link: a codec, message builders, command expiry.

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
- Builders for HEARTBEAT, STATUSTEXT (split into chunks when long),
  COMMAND_ACK, COMMAND_LONG with our request id and expiry, QDD_EVENT and the
  saturating QDD_HIGH_LATENCY.
- :func:`encode_expiry` / :func:`decode_expiry`: a Unix time carried exactly
  (to 1/256 s) in two float32 command parameters (the scheme is documented in
  ``dialect/qdd.xml``).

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

from ..config.link import DEFAULT_MAX_AGE_S, SigningConfig, device_key
from ..errors import FrameError, SignatureError
from .dialect import qdd as mav2

Message = mav2.MAVLink_message

#: 2015-01-01T00:00:00Z as Unix time: the MAVLink signing epoch.
SIGNING_EPOCH_UNIX = 1_420_070_400
#: Signing timestamps count 10 us.
SIGNING_TICKS_PER_S = 100_000

STATUSTEXT_LEN = 50
EVENT_TEXT_LEN = 50

#: The expiry's high part counts this many seconds; the low part is below it.
EXPIRY_SPLIT_S = 65536
#: The low part's step: 8 fractional bits keep it exact in float32.
EXPIRY_STEP_S = 1.0 / 256.0
_FLOAT32_INT_LIMIT = 1 << 24  # integers below this are exact in float32

_MAGIC_V2 = 0xFD
_HEADER_LEN = 10
_CRC_LEN = 2
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01

_MAV_STATES = frozenset(range(mav2.MAV_STATE_UNINIT, mav2.MAV_STATE_FLIGHT_TERMINATION + 1))
_QDD_STATES = frozenset(range(mav2.QDD_STATE_BOOT, mav2.QDD_STATE_FAULT + 1))
_MAV_RESULTS = frozenset(mav2.enums["MAV_RESULT"]) - {mav2.MAV_RESULT_ENUM_END}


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


# -- builders -----------------------------------------------------------------------------

def _require(ok: bool, what: str) -> None:
    if not ok:
        raise FrameError(what)


def _uint(value: int, bits: int, name: str) -> int:
    _require(isinstance(value, int) and 0 <= value < 1 << bits,
             f"{name} {value!r} is not a uint{bits}")
    return value


def _utf8_prefix(text: str, limit: int) -> bytes:
    """The longest UTF-8 encoding of a prefix of ``text`` that fits ``limit`` bytes."""
    raw = text.encode("utf-8")
    if len(raw) <= limit:
        return raw
    cut = limit
    while cut > 0 and (raw[cut] & 0xC0) == 0x80:  # do not split a character
        cut -= 1
    return raw[:cut]


def text_of(msg: Message) -> str:
    """The ``text`` of a STATUSTEXT or QDD_EVENT as UTF-8 (pymavlink's ``.text`` is ASCII)."""
    raw = getattr(msg, "_text_raw", None)
    if isinstance(raw, bytes | bytearray):
        return bytes(raw).split(b"\x00", 1)[0].decode("utf-8", errors="replace")
    return str(getattr(msg, "text", ""))


def heartbeat(state: int, *, armed: bool, system_status: int,
              mav_type: int = mav2.MAV_TYPE_SERVO) -> mav2.MAVLink_heartbeat_message:
    """HEARTBEAT for the appliance in ``state`` (a QDD_STATE value).

    ``custom_mode`` is the state, ``base_mode`` has CUSTOM_MODE_ENABLED and, when
    ``armed`` (the motor may carry current), SAFETY_ARMED; ``system_status`` is a
    MAV_STATE. The autopilot is MAV_AUTOPILOT_INVALID (we are not a flight
    controller); the type defaults to MAV_TYPE_SERVO, MAVLink's type for an
    actuator component.
    """
    _require(state in _QDD_STATES, f"state {state!r} is not a QDD_STATE")
    _require(system_status in _MAV_STATES, f"system_status {system_status!r} is not a MAV_STATE")
    base_mode = mav2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        base_mode |= mav2.MAV_MODE_FLAG_SAFETY_ARMED
    return mav2.MAVLink_heartbeat_message(
        type=_uint(mav_type, 8, "mav_type"), autopilot=mav2.MAV_AUTOPILOT_INVALID,
        base_mode=base_mode, custom_mode=state, system_status=system_status,
        mavlink_version=3)


def statustext(severity: int, text: str) -> mav2.MAVLink_statustext_message:
    """One STATUSTEXT: ``text`` cut to 50 bytes of UTF-8 (never inside a character)."""
    _require(severity in range(8), f"severity {severity!r} is not a MAV_SEVERITY")
    return mav2.MAVLink_statustext_message(severity, _utf8_prefix(text, STATUSTEXT_LEN), 0, 0)


def statustext_chunks(severity: int, text: str, *, chunk_id: int,
                      max_chunks: int = 8) -> list[mav2.MAVLink_statustext_message]:
    """STATUSTEXTs carrying ``text``: one if it fits 50 bytes, else chunks of it.

    Chunks share ``id = chunk_id`` (1..65535, unique among recent long texts) and
    count ``chunk_seq`` from 0; the last one is shorter than 50 bytes, so its
    padding holds the null that ends the text (an empty chunk is added when the
    text fills the last one). Text beyond ``max_chunks`` (<= 256) is cut.
    """
    _require(severity in range(8), f"severity {severity!r} is not a MAV_SEVERITY")
    raw = text.encode("utf-8")
    if len(raw) <= STATUSTEXT_LEN:
        return [mav2.MAVLink_statustext_message(severity, raw, 0, 0)]
    _require(1 <= chunk_id <= 0xFFFF, f"chunk_id {chunk_id!r} is not in 1..65535")
    _require(1 <= max_chunks <= 256, f"max_chunks {max_chunks!r} is not in 1..256")
    pieces: list[bytes] = []
    rest = text
    while rest and len(pieces) < max_chunks:
        piece = _utf8_prefix(rest, STATUSTEXT_LEN)
        if not piece:  # pragma: no cover - a character is at most 4 bytes
            break
        pieces.append(piece)
        rest = rest[len(piece.decode("utf-8")):]
    if len(pieces[-1]) == STATUSTEXT_LEN:
        if len(pieces) < max_chunks:
            pieces.append(b"")
        else:
            pieces[-1] = _utf8_prefix(pieces[-1].decode("utf-8"), STATUSTEXT_LEN - 1)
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


def command_ack(command: int, result: int, *, target_system: int, target_component: int,
                progress: int = 0, result_param2: int = 0) -> mav2.MAVLink_command_ack_message:
    """COMMAND_ACK: ``result`` is a MAV_RESULT; ``progress`` a percentage when IN_PROGRESS,
    else a QDD_CMD_REASON; ``result_param2`` echoes the command's request id."""
    _require(result in _MAV_RESULTS, f"result {result!r} is not a MAV_RESULT")
    _require(isinstance(result_param2, int) and -(1 << 31) <= result_param2 < 1 << 31,
             f"result_param2 {result_param2!r} is not an int32")
    return mav2.MAVLink_command_ack_message(
        _uint(command, 16, "command"), result, _uint(progress, 8, "progress"), result_param2,
        _uint(target_system, 8, "target_system"), _uint(target_component, 8, "target_component"))


def encode_expiry(unix_s: float) -> tuple[float, float]:
    """(param6, param7) carrying the expiry ``unix_s``, rounded down to 1/256 s.

    param6 = floor(E / 65536) and param7 = E - 65536 * param6: both exact in float32.
    """
    _require(isinstance(unix_s, int | float) and math.isfinite(unix_s) and unix_s >= 0,
             f"expiry {unix_s!r} is not a finite, non-negative Unix time")
    steps = math.floor(unix_s / EXPIRY_STEP_S)
    per_high = int(EXPIRY_SPLIT_S / EXPIRY_STEP_S)
    high, low_steps = divmod(steps, per_high)
    _require(high < _FLOAT32_INT_LIMIT, f"expiry {unix_s!r} is too far in the future")
    return float(high), low_steps * EXPIRY_STEP_S


def decode_expiry(param6: float, param7: float) -> float | None:
    """The expiry (Unix time, s) in a command's params 6 and 7; None if absent or malformed.

    Absent: both 0, or either NaN. Malformed: param6 not a whole number in
    [0, 2^24), or param7 outside [0, 65536). Either way the command must be refused
    (except an emergency stop).
    """
    if math.isnan(param6) or math.isnan(param7) or (param6 == 0 and param7 == 0):
        return None
    if not (math.isfinite(param6) and param6 == math.floor(param6)
            and 0 <= param6 < _FLOAT32_INT_LIMIT):
        return None
    if not (math.isfinite(param7) and 0 <= param7 < EXPIRY_SPLIT_S):
        return None
    return param6 * EXPIRY_SPLIT_S + param7


def decode_request_id(param5: float) -> int:
    """A command's request id (param5): an integer 1..2^24-1, else 0 (none)."""
    if math.isfinite(param5) and param5 == math.floor(param5) and 1 <= param5 < _FLOAT32_INT_LIMIT:
        return int(param5)
    return 0


def command_long(command: int, *, target_system: int, target_component: int,
                 expires_at: float | None, request_id: int = 0,
                 params: Sequence[float] = (), confirmation: int = 0,
                 ) -> mav2.MAVLink_command_long_message:
    """COMMAND_LONG for one of our commands: ``params`` are param1..4, then the request id
    (param5) and the expiry (params 6, 7; ``None`` sends none, which only ESTOP accepts)."""
    _require(len(params) <= 4, f"{len(params)} params: our commands take at most 4")
    _require(0 <= request_id < _FLOAT32_INT_LIMIT, f"request_id {request_id!r} is not in "
             "0..16777215")
    p = [float(v) for v in params] + [0.0] * (4 - len(params))
    p6, p7 = (0.0, 0.0) if expires_at is None else encode_expiry(expires_at)
    return mav2.MAVLink_command_long_message(
        _uint(target_system, 8, "target_system"), _uint(target_component, 8, "target_component"),
        _uint(command, 16, "command"), _uint(confirmation, 8, "confirmation"),
        p[0], p[1], p[2], p[3], float(request_id), p6, p7)


def event(t_s: float, seq: int, *, from_state: int, to_state: int, fault_flags: int,
          cause: int, text: str, value: float = math.nan, force: float = math.nan,
          position: float = math.nan) -> mav2.MAVLink_qdd_event_message:
    """QDD_EVENT at ``t_s`` seconds since start; ``text`` cut to 50 bytes of UTF-8."""
    _require(from_state in _QDD_STATES and to_state in _QDD_STATES,
             f"states {from_state!r} -> {to_state!r} are not QDD_STATEs")
    _require(cause in mav2.enums["QDD_EVENT_CAUSE"] and cause != mav2.QDD_EVENT_CAUSE_ENUM_END,
             f"cause {cause!r} is not a QDD_EVENT_CAUSE")
    return mav2.MAVLink_qdd_event_message(
        boot_ms(t_s), _uint(seq, 32, "seq"), from_state, to_state,
        _uint(fault_flags, 32, "fault_flags"), cause, value, force, position,
        _utf8_prefix(text, EVENT_TEXT_LEN))


def _sat(value: float, scale: float, lo: int, hi: int, invalid: int) -> int:
    if math.isnan(value):
        return invalid
    scaled = value * scale
    return lo if scaled <= lo else hi if scaled >= hi else round(scaled)


def high_latency(t_s: float, *, state: int, fault_flags: int, force_setpoint: float,
                 force_mean: float, force_max: float, position_mm: float,
                 temperature_c: float, events: int, last_event_seq: int,
                 last_command: int = 0, last_command_id: int = 0,
                 last_command_result: int = mav2.MAV_RESULT_ACCEPTED,
                 ) -> mav2.MAVLink_qdd_high_latency_message:
    """QDD_HIGH_LATENCY from plain values (N, mm, C); every field saturates, NaN is 'unknown'."""
    _require(state in _QDD_STATES, f"state {state!r} is not a QDD_STATE")
    _require(last_command_result in _MAV_RESULTS,
             f"last_command_result {last_command_result!r} is not a MAV_RESULT")
    return mav2.MAVLink_qdd_high_latency_message(
        time_boot_ms=boot_ms(t_s), state=state, fault_flags=_uint(fault_flags, 32, "fault_flags"),
        force_setpoint=_sat(force_setpoint, 100.0, -32767, 32767, -32768),
        force_mean=_sat(force_mean, 100.0, -32767, 32767, -32768),
        force_max=_sat(force_max, 100.0, -32767, 32767, -32768),
        position=_sat(position_mm, 1000.0, 0, 65534, 65535),
        temperature=_sat(temperature_c, 1.0, -127, 127, -128),
        events=min(max(events, 0), 0xFFFF),
        last_event_seq=_uint(last_event_seq, 32, "last_event_seq"),
        last_command=_uint(last_command, 16, "last_command"),
        last_command_id=_uint(last_command_id, 32, "last_command_id"),
        last_command_result=last_command_result)


__all__ = [
    "DEFAULT_MAX_AGE_S", "EXPIRY_SPLIT_S", "EXPIRY_STEP_S", "SIGNING_EPOCH_UNIX",
    "LinkCounters", "MavCodec", "Message", "SigningConfig", "TextJoiner", "boot_ms",
    "boot_us",
    "command_ack", "command_long", "decode_expiry", "decode_request_id", "device_key",
    "encode_expiry",
    "event", "heartbeat", "high_latency", "signing_timestamp", "statustext",
    "statustext_chunks", "text_of",
]
