"""A Robotiq FT 300 on a pseudo-terminal, for tests and the virtual bench.

The emulator owns both ends of a pty (``os.openpty``). The driver opens
:attr:`Ft300Emulator.port` (the slave path) with pyserial exactly as it would open
/dev/ttyUSB0. A thread, started by :meth:`Ft300Emulator.start` and joined by
:meth:`Ft300Emulator.close`, waits on the master side for the start-stream
command, answers it as the sensor does (the FC16 echo), then writes one frame
per period whose Fz is ``force(t)`` (``t`` from the injected clock), until a run
of 0xFF bytes stops it.

Fault knobs, safe to change while it runs: ``corrupt_fraction`` (that share of
frames get one byte flipped, so their CRC fails), ``inject_garbage(n)`` (a burst
of random bytes before the next frame), ``garbage_only`` (random bytes instead of
frames) and ``pause()`` (silence, after the frame in flight is counted).

There is no baud-rate pacing on a pty: a frame arrives at once. The period is
kept against absolute deadlines on the clock, which must be real monotonic time.
"""

from __future__ import annotations

import os
import random
import select
import threading
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from ..clock import MonotonicClock
from ..errors import QddError
from ..hardware.ft300 import FRAME_LEN, START_STREAM_COMMAND, crc16_modbus, encode_stream_frame

#: A run of this many 0xFF bytes stops the stream (drivers send 50).
STOP_RUN = 10
_START_REPLY_BODY = START_STREAM_COMMAND[:6]  # FC16 reply: slave, fc, address, count
START_REPLY = _START_REPLY_BODY + crc16_modbus(_START_REPLY_BODY).to_bytes(2, "little")
_IDLE_WAIT_S = 0.02  # how often the thread looks at the stop flag when idle


class EmulatorError(QddError):
    """The FT300 emulator failed (its thread raised, or it would not stop)."""

    code = "ft300-emulator"


@dataclass(slots=True)
class EmulatorCounters:
    start_commands: int = 0
    stop_commands: int = 0
    frames_sent: int = 0  # written whole, corrupted ones included
    frames_corrupted: int = 0
    frames_dropped: int = 0  # the pty buffer was full (nobody reading)
    garbage_bytes: int = 0


class Ft300Emulator:
    def __init__(
        self,
        force: Callable[[float], float],
        *,
        rate_hz: float = 100.0,
        clock: Callable[[], float] | None = None,
        seed: int = 0,
        reply_to_start: bool = True,
    ) -> None:
        if not rate_hz > 0:
            raise EmulatorError(f"rate_hz must be positive, got {rate_hz!r}")
        self._force = force
        self.period = 1.0 / rate_hz
        self._clock = clock if clock is not None else MonotonicClock().now
        self._rng = random.Random(seed)
        self._reply_to_start = reply_to_start
        self.corrupt_fraction = 0.0
        self.garbage_only = False
        self.paused = False
        self.counters = EmulatorCounters()
        #: Fz of every intact frame sent, as the frame carries it (N, quantised).
        self.sent_fz: deque[float] = deque(maxlen=100_000)
        self.streaming = False
        self._garbage = bytearray()
        self._lock = threading.Lock()
        self._ticking = threading.Lock()  # held for a whole tick: pause() waits for it
        self._rx = bytearray()
        self._next = 0.0
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline until pyserial opens it
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)

    # --- lifecycle --------------------------------------------------------------------

    def start(self) -> Ft300Emulator:
        if self._thread is not None:
            raise EmulatorError("emulator already started")
        self._thread = threading.Thread(target=self._run, name="ft300-emulator", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread, close both pty ends; re-raise what the thread raised."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=2.0)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1
        if thread is not None and thread.is_alive():
            raise EmulatorError("emulator thread did not stop within 2 s")
        error, self._error = self._error, None
        if error is not None:
            raise EmulatorError(f"emulator thread failed: {error!r}") from error

    def __enter__(self) -> Ft300Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def inject_garbage(self, n: int) -> None:
        """Send ``n`` random bytes before the next frame."""
        with self._lock:
            self._garbage += self._rng.randbytes(n)

    # --- the thread -------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                wait = _IDLE_WAIT_S
                if self.streaming:
                    wait = min(wait, max(0.0, self._next - self._clock()))
                readable, _, _ = select.select([self._master], [], [], wait)
                if readable:
                    self._receive()
                if self.streaming and self._clock() >= self._next:
                    self._tick()
        except BaseException as exc:  # reported by close()
            self._error = exc

    def _receive(self) -> None:
        try:
            self._rx += os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        stop = b"\xff" * STOP_RUN
        while True:
            at_start, at_stop = self._rx.find(START_STREAM_COMMAND), self._rx.find(stop)
            if at_start < 0 and at_stop < 0:
                break
            if at_stop < 0 or 0 <= at_start < at_stop:
                del self._rx[: at_start + len(START_STREAM_COMMAND)]
                self._on_start()
            else:
                del self._rx[: at_stop + STOP_RUN]
                if self.streaming:  # the rest of the 0xFF run stops nothing more
                    self.counters.stop_commands += 1
                self.streaming = False
        keep = max(len(START_STREAM_COMMAND), STOP_RUN) - 1
        del self._rx[:-keep]

    def _on_start(self) -> None:
        self.counters.start_commands += 1
        if self._reply_to_start:
            self._write(START_REPLY)
        self.streaming = True
        self._next = self._clock()

    def pause(self) -> None:
        """Go silent, after the frame in flight (if any) is written and counted: from
        the return on, the counters and ``sent_fz`` stand still."""
        with self._ticking:
            self.paused = True

    def _tick(self) -> None:
        with self._ticking:
            self._tick_unlocked()

    def _tick_unlocked(self) -> None:
        now = self._clock()
        self._next += self.period
        if self._next <= now:  # fell behind: resynchronise, no burst
            self._next = now + self.period
        if self.paused:
            return
        if self.garbage_only:
            self._send_garbage(self._rng.randbytes(FRAME_LEN))
            return
        with self._lock:
            garbage, self._garbage = bytes(self._garbage), bytearray()
        if garbage:
            self._send_garbage(garbage)
        frame = bytearray(encode_stream_frame(0.0, 0.0, self._force(now), 0.0, 0.0, 0.0))
        corrupt = self._rng.random() < self.corrupt_fraction
        if corrupt:  # any single-byte change is caught by CRC16
            frame[self._rng.randrange(2, FRAME_LEN)] ^= 0xFF
        if self._write(bytes(frame)):
            self.counters.frames_sent += 1
            if corrupt:
                self.counters.frames_corrupted += 1
            else:
                self.sent_fz.append(int.from_bytes(frame[6:8], "little", signed=True) / 100)
        else:
            self.counters.frames_dropped += 1

    def _send_garbage(self, data: bytes) -> None:
        if self._write(data):
            self.counters.garbage_bytes += len(data)

    def _write(self, data: bytes) -> bool:
        try:
            return os.write(self._master, data) == len(data)
        except BlockingIOError:
            return False
