"""Robotiq FT 300 force/torque sensor over a serial port (Modbus RTU stream mode).

The sensor talks Modbus RTU at 19200 baud 8N1, slave id 9. Writing 0x0200 to
register 410 starts a 100 Hz stream of 16-byte frames: the header 20 4E, six
little-endian int16 (Fx Fy Fz in N/100, Mx My Mz in Nm/1000) and a CRC16-Modbus
of the first 14 bytes, LSB first. About 0.5 s of 0xFF bytes stops the stream.

:class:`Ft300` takes an injected port (``serial.Serial`` opened with ``timeout=0``,
or any object with ``read``/``write``/``reset_input_buffer``) and an injected
clock. :meth:`Ft300.feed` is the pure parser; :meth:`Ft300.poll` reads what the
port has without blocking and returns :class:`~qdd_appliance.plant.ft300.ForceSample`
values, the same type the virtual plant's sensor model produces.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

from ..errors import ConfigError, EncodeError, QddError
from .forcesample import ForceSample

BAUDRATE = 19200
SLAVE_ID = 9
HEADER = b"\x20\x4e"
FRAME_LEN = 16
#: FC16: write 0x0200 to register 410 (start streaming). The last two bytes are the CRC.
START_STREAM_COMMAND = bytes.fromhex("09 10 01 9A 00 01 02 02 00 CD CA")
#: What drivers send to stop the stream (the manual asks for about 0.5 s of 0xFF).
STOP_STREAM_BYTES = b"\xff" * 50
#: Line time of one byte (start bit, 8 data bits, stop bit) and of one frame.
BYTE_TIME_S = 10 / BAUDRATE
FRAME_TIME_S = FRAME_LEN * BYTE_TIME_S
FORCE_SCALE = 100.0  # counts per N
TORQUE_SCALE = 1000.0  # counts per Nm
_PAYLOAD = struct.Struct("<6h")
_READ_CHUNK = 4096
_MAX_CHUNKS_PER_POLL = 16  # 64 KiB: ~34 s of stream; bounds one poll against a babbling port

StreamState = Literal["streaming", "stalled", "invalid"]


class Ft300Error(QddError):
    """The FT300's serial port could not be opened, read or written."""

    code = "ft300"


class SerialPort(Protocol):
    """What the driver needs of a port. ``read`` must not block (``timeout=0``)."""

    def read(self, size: int = ...) -> bytes: ...

    def write(self, data: bytes) -> int | None: ...

    def reset_input_buffer(self) -> None: ...


@dataclass(frozen=True, slots=True)
class Wrench:
    """One decoded stream frame, in the sensor's own axes (N and Nm)."""

    fx: float
    fy: float
    fz: float
    mx: float
    my: float
    mz: float


@dataclass(slots=True)
class StreamCounters:
    frames_good: int = 0
    frames_corrupt: int = 0  # a header followed by 14 bytes whose CRC did not match
    bytes_discarded: int = 0  # every byte that was not part of a good frame
    bytes_received: int = 0


def crc16_modbus(data: bytes | bytearray) -> int:
    """CRC16-Modbus (init 0xFFFF, reflected poly 0xA001). Sent LSB first."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def _counts(value: float, scale: float, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise EncodeError(f"FT300 {name} must be a finite number, got {value!r}")
    return max(-32768, min(32767, round(value * scale)))  # saturate, never wrap


def encode_stream_frame(fx: float, fy: float, fz: float, mx: float, my: float,
                        mz: float) -> bytes:
    """The 16-byte stream frame the sensor sends for this wrench (values saturate at int16)."""
    names = ("fx", "fy", "fz", "mx", "my", "mz")
    scales = (FORCE_SCALE,) * 3 + (TORQUE_SCALE,) * 3
    counts = [_counts(v, s, n) for v, s, n in zip((fx, fy, fz, mx, my, mz), scales, names,
                                                   strict=True)]
    body = HEADER + _PAYLOAD.pack(*counts)
    return body + crc16_modbus(body).to_bytes(2, "little")


def _decode_payload(frame: bytes | bytearray) -> Wrench:
    c = _PAYLOAD.unpack_from(frame, 2)
    return Wrench(c[0] / FORCE_SCALE, c[1] / FORCE_SCALE, c[2] / FORCE_SCALE,
                  c[3] / TORQUE_SCALE, c[4] / TORQUE_SCALE, c[5] / TORQUE_SCALE)


class StreamParser:
    """Bytes in, good frames out: resyncs on 20 4E, drops frames whose CRC fails. Never raises."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._start = 0  # stream offset of _buf[0]
        self.counters = StreamCounters()

    @property
    def pending(self) -> int:
        """Bytes held back: a possible frame start still waiting for the rest."""
        return len(self._buf)

    def reset(self) -> None:
        self._discard(len(self._buf))

    def feed(self, data: bytes) -> list[tuple[Wrench, int]]:
        """Each good frame with the stream offset of its last byte + 1."""
        self._buf += data
        self.counters.bytes_received += len(data)
        out: list[tuple[Wrench, int]] = []
        while True:
            at = self._buf.find(HEADER)
            if at < 0:  # keep a trailing 0x20: it may be the first half of a header
                self._discard(len(self._buf) - (1 if self._buf.endswith(HEADER[:1]) else 0))
                return out
            self._discard(at)
            if len(self._buf) < FRAME_LEN:
                return out
            if crc16_modbus(self._buf[:14]) == int.from_bytes(self._buf[14:16], "little"):
                out.append((_decode_payload(self._buf), self._start + FRAME_LEN))
                self.counters.frames_good += 1
                del self._buf[:FRAME_LEN]
                self._start += FRAME_LEN
            else:  # skip only the header's first byte: a real frame may start inside
                self.counters.frames_corrupt += 1
                self._discard(1)

    def _discard(self, n: int) -> None:
        if n > 0:
            del self._buf[:n]
            self._start += n
            self.counters.bytes_discarded += n


class Ft300:
    """The sensor on an injected port. One owner (the control loop) polls it."""

    def __init__(
        self,
        port: SerialPort,
        clock: Callable[[], float],
        *,
        axis_sign: int = 1,
        stall_after_s: float = 0.080,
        invalid_after_s: float = 0.160,
        name: str = "FT300",
    ) -> None:
        if axis_sign not in (1, -1) or isinstance(axis_sign, bool):
            raise ConfigError(f"must be +1 or -1, got {axis_sign!r}", key="ft300.axis_sign")
        for key, value in (("stall_after_s", stall_after_s), ("invalid_after_s", invalid_after_s)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"must be a positive number of seconds, got {value!r}",
                                  key=f"ft300.{key}")
        self.port = port
        self.name = name
        self.axis_sign = axis_sign
        self.stall_after_s = float(stall_after_s)
        self.invalid_after_s = float(invalid_after_s)
        self._clock = clock
        self._parser = StreamParser()
        self.offset_n = 0.0
        self.latest: ForceSample | None = None
        self.latest_wrench: Wrench | None = None
        since = clock()
        self.last_byte_time = since  # or when streaming was (re)started
        self.last_frame_time = since

    @property
    def counters(self) -> StreamCounters:
        return self._parser.counters

    # --- commands ---------------------------------------------------------------------

    def start_streaming(self) -> None:
        """Drop stale input, then ask the sensor to stream. The dropout timers restart."""
        self._io("reset the input buffer of", self.port.reset_input_buffer)
        self._parser.reset()
        self._write(START_STREAM_COMMAND)
        self.last_byte_time = self.last_frame_time = self._clock()

    def stop_streaming(self) -> None:
        """Send 50 x 0xFF, as drivers do (about 26 ms of line time at 19200 baud).

        The manual asks for about 0.5 s of 0xFF; call again if the stream goes on.
        """
        self._write(STOP_STREAM_BYTES)

    def _write(self, data: bytes) -> None:
        self._io("write to", lambda: self.port.write(data))

    def _io(self, what: str, op: Callable[[], object]) -> object:
        try:
            return op()
        except OSError as exc:  # serial.SerialException is an OSError
            raise Ft300Error(f"cannot {what} {self.name} port: {exc}") from exc

    # --- data -------------------------------------------------------------------------

    def feed(self, data: bytes) -> list[Wrench]:
        """Parse raw bytes (no clock, no port). Garbage and bad-CRC frames are counted."""
        return [w for w, _ in self._parser.feed(data)]

    def poll(self) -> list[ForceSample]:
        """Every frame that arrived since the last poll, oldest first. Never blocks.

        ``t_available`` is now. ``t_measured`` is now minus the frame's own line time
        and that of every byte that came after it: the latest moment the sensor can
        have begun sending it (its internal sampling delay is not known here).
        """
        data = bytearray()
        for _ in range(_MAX_CHUNKS_PER_POLL):
            chunk = self._io("read from", lambda: self.port.read(_READ_CHUNK))
            if not isinstance(chunk, bytes | bytearray) or not chunk:
                break
            data += chunk
        now = self._clock()
        if not data:
            return []
        self.last_byte_time = now
        frames = self._parser.feed(bytes(data))
        end_of_data = self._parser.counters.bytes_received
        out: list[ForceSample] = []
        for wrench, end in frames:
            after = end_of_data - end
            t_measured = now - FRAME_TIME_S - after * BYTE_TIME_S
            out.append(ForceSample(t_measured, now, self.axis_sign * wrench.fz - self.offset_n))
            self.latest_wrench = wrench
        if out:
            self.latest = out[-1]
            self.last_frame_time = now
        return out

    def zero(self) -> None:
        """Make the latest sample read zero from now on (a software tare)."""
        if self.latest_wrench is None:
            raise Ft300Error(f"cannot zero {self.name}: no valid frame received yet")
        self.offset_n = self.axis_sign * self.latest_wrench.fz

    def close(self) -> None:
        """Close the port if it can be closed (``serial.Serial`` can)."""
        close = getattr(self.port, "close", None)
        if callable(close):
            self._io("close", close)

    def __enter__(self) -> Ft300:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stream_state(self, now: float) -> StreamState:
        """``invalid``: no good frame for invalid_after_s; ``stalled``: no byte for
        stall_after_s; else ``streaming``. Before any byte, times count from start."""
        if now - self.last_frame_time >= self.invalid_after_s:
            return "invalid"
        if now - self.last_byte_time >= self.stall_after_s:
            return "stalled"
        return "streaming"


def open_ft300(port: str, clock: Callable[[], float], *, axis_sign: int = 1,
               stall_after_s: float = 0.080, invalid_after_s: float = 0.160) -> Ft300:
    """Open ``port`` (e.g. /dev/ttyUSB0) at 19200 8N1, non-blocking, exclusive."""
    import serial  # pyserial

    try:
        ser = serial.Serial(port, baudrate=BAUDRATE, bytesize=serial.EIGHTBITS,
                            parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                            timeout=0, write_timeout=1.0, exclusive=True)
    except (OSError, ValueError) as exc:
        raise Ft300Error(f"cannot open FT300 serial port {port!r}: {exc}") from exc
    try:
        return Ft300(ser, clock, axis_sign=axis_sign, stall_after_s=stall_after_s,
                     invalid_after_s=invalid_after_s, name=f"FT300 ({port})")
    except QddError:
        ser.close()
        raise
