"""A python-can bus between two processes: one end of a Unix socket pair per node.

:class:`IpcBus` is a :class:`can.BusABC` backend over one end of a connected
``AF_UNIX`` / ``SOCK_SEQPACKET`` pair (:func:`socket_pair`): a CAN bus with two
nodes on it. What one end sends, the other receives, in order, one datagram per
frame (:data:`FRAME`, 22 bytes); a node does not receive its own frames. The pair has
no address and no port, so no traffic can leave the host.

- ``recv(timeout)`` waits at most ``timeout`` (``select``; 0 never blocks and makes
  no ``select``, None waits).
- ``send(msg, timeout)`` waits at most ``timeout`` for room in the socket's buffer
  (about :data:`SEND_BUFFER_BYTES`: thousands of frames), then raises.
- Each frame is stamped ``time.time()`` when it is sent, like python-can's ``virtual``.
- When the other end closes, ``recv`` and ``send`` raise :class:`can.CanOperationError`
  and :attr:`IpcBus.peer_closed` is set: a closed peer never looks like a quiet bus.
- ``recv_frame_nowait()`` and ``send_frame_nowait(frame)`` carry the codec's
  :class:`~qdd_appliance.protocol.CanFrame` directly, without python-can's
  :class:`can.Message` (:class:`~qdd_appliance.bus.FrameBus`: the control loop's two
  bus calls per tick).
- ``shutdown()`` closes this end (the peer then sees the close); it is idempotent.

Classic CAN only (up to 8 data bytes, 11- or 29-bit ids); every error is a
:class:`can.CanOperationError`.
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import time

import can
import can.typechecking

from ..hardware.bus import recv_frame
from ..protocol.frame import CanFrame

#: timestamp (s, f64), arbitration id (u32), flags (u8), dlc (u8), data (8 bytes, padded)
FRAME = struct.Struct("<dIBB8s")
FLAG_EXTENDED = 0x01
FLAG_REMOTE = 0x02
FLAG_ERROR = 0x04
MAX_STANDARD_ID = 0x7FF
MAX_EXTENDED_ID = 0x1FFF_FFFF
#: asked for on both ends (the kernel doubles it, and caps it at net.core.wmem_max)
SEND_BUFFER_BYTES = 1 << 20
_new = tuple.__new__


def socket_pair() -> tuple[socket.socket, socket.socket]:
    """Two connected ends of a bus, one for each process."""
    ends = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for end in ends:
        with contextlib.suppress(OSError):  # a smaller buffer still works
            end.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
    return ends


def encode(msg: can.Message) -> bytes:
    """One frame as :data:`FRAME`, stamped now; CanOperationError if it is not classic CAN."""
    data = bytes(msg.data or b"")
    if msg.is_fd or len(data) > 8 or not 0 <= msg.dlc <= 8:
        raise can.CanOperationError(f"only classic CAN frames (<= 8 bytes) fit: {msg}")
    limit = MAX_EXTENDED_ID if msg.is_extended_id else MAX_STANDARD_ID
    if not 0 <= msg.arbitration_id <= limit:
        raise can.CanOperationError(f"arbitration id 0x{msg.arbitration_id:X} out of range")
    flags = ((FLAG_EXTENDED if msg.is_extended_id else 0)
             | (FLAG_REMOTE if msg.is_remote_frame else 0)
             | (FLAG_ERROR if msg.is_error_frame else 0))
    dlc = msg.dlc if msg.is_remote_frame else len(data)
    return FRAME.pack(time.time(), msg.arbitration_id, flags, dlc, data)


def fields(record: bytes) -> tuple[float, int, int, int, bytes]:
    """A received :data:`FRAME`'s timestamp, id, flags, dlc and data (``dlc`` bytes);
    CanOperationError if it is not one."""
    if len(record) != FRAME.size:
        raise can.CanOperationError(f"{len(record)}-byte record is not a frame "
                                    f"({FRAME.size} bytes)")
    timestamp, arbitration_id, flags, dlc, data = FRAME.unpack(record)
    # python-can's own check (check=True) costs as much as the rest of a receive: the
    # record's fields are checked here instead (the data can be no longer than 8 bytes)
    if dlc > 8 or not 0 <= arbitration_id <= (MAX_EXTENDED_ID if flags & FLAG_EXTENDED
                                              else MAX_STANDARD_ID):
        raise can.CanOperationError(f"malformed frame: id 0x{arbitration_id:X}, dlc {dlc}")
    return timestamp, arbitration_id, flags, dlc, data[:dlc]


def decode(record: bytes, channel: str | None = None) -> can.Message:
    """A received :data:`FRAME` as a message; CanOperationError if it is not one."""
    timestamp, arbitration_id, flags, dlc, data = fields(record)
    remote = bool(flags & FLAG_REMOTE)
    return can.Message(timestamp=timestamp, arbitration_id=arbitration_id,
                       is_extended_id=bool(flags & FLAG_EXTENDED), is_remote_frame=remote,
                       is_error_frame=bool(flags & FLAG_ERROR), dlc=dlc,
                       data=None if remote else data, channel=channel)


class IpcBus(can.BusABC):
    """One node's end of a two-node bus between processes (see the module doc)."""

    def __init__(self, sock: socket.socket, *, channel: str = "ipc",
                 can_filters: can.typechecking.CanFilters | None = None, **kwargs: object) -> None:
        if sock.family != socket.AF_UNIX or sock.type != socket.SOCK_SEQPACKET:
            raise can.CanInitializationError("IpcBus needs an AF_UNIX SOCK_SEQPACKET socket")
        sock.setblocking(False)
        self._sock = sock
        self._poller = select.poll()
        self._poller.register(sock, select.POLLIN)
        self._ask_first = False  # a frame was just read: poll before the next recv
        self.channel_info = f"{channel} (unix seqpacket fd {sock.fileno()})"
        self._channel = channel
        self.peer_closed = False
        self.frames_sent = 0
        self.frames_received = 0
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_open()
        record = encode(msg)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                self._sock.send(record, socket.MSG_NOSIGNAL)
            except BlockingIOError:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise can.CanOperationError(
                        f"{self._channel}: transmit buffer full for {timeout:g} s "
                        f"(the other end is not reading)") from None
                self._select(write=True, timeout=left)
                continue
            except OSError as exc:
                raise self._failure("send", exc) from exc
            self.frames_sent += 1
            return

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """As python-can's, with a direct path for ``timeout`` 0 and no filters (the
        control loop's drain, every tick), which skips the generic loop's clock reads."""
        if timeout == 0.0 and not self._filters:
            return self._recv_internal(0.0)[0]
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        # timeout 0 (the control loop's poll, every tick): the non-blocking recv alone
        # answers, one system call instead of two
        if timeout != 0.0 and not self._select(write=False, timeout=timeout):
            return None, False
        record = self._record()
        if record is None:
            return None, False
        return decode(record, self._channel), False

    def _record(self) -> bytes | None:
        """The next record waiting, or None (the socket is non-blocking). Right after a
        record, the next is rarely there (the loop's drain reads one status a tick), and
        a recv that finds nothing raises, which costs twice a poll: so then poll first."""
        if self._ask_first and not self._poller.poll(0):
            self._ask_first = False
            return None
        try:
            record = self._sock.recv(FRAME.size + 1)  # one byte more shows an oversize record
        except BlockingIOError:
            self._ask_first = False
            return None
        except OSError as exc:
            raise self._failure("receive", exc) from exc
        if not record:
            self.peer_closed = True
            raise can.CanOperationError(f"{self._channel}: the other end closed the bus")
        self.frames_received += 1
        self._ask_first = True
        return record

    def recv_frame_nowait(self) -> tuple[CanFrame, float] | None:
        """The next data frame waiting and its timestamp, or None (never blocks). Error
        and remote frames are skipped, as :func:`~qdd_appliance.bus.recv_frame` does."""
        if self._filters:  # python-can's filtering: its generic receive
            return recv_frame(self, 0.0)
        self._check_open()
        while True:
            record = self._record()
            if record is None:
                return None
            timestamp, arbitration_id, flags, _, data = fields(record)
            if not flags & (FLAG_REMOTE | FLAG_ERROR):
                # (the tuple built directly: the named tuple's constructor costs twice)
                frame = _new(CanFrame, (arbitration_id, data, bool(flags & FLAG_EXTENDED)))
                return frame, timestamp

    def send_frame_nowait(self, frame: CanFrame) -> None:
        """Send ``frame``; if the socket's buffer is full, wait for room as ``send`` does
        with its default 10 ms."""
        self._check_open()
        arbitration_id, data, extended = frame
        n = len(data)
        if n > 8 or not 0 <= arbitration_id <= (MAX_EXTENDED_ID if extended
                                                else MAX_STANDARD_ID):
            raise can.CanOperationError(f"not a classic CAN frame: {frame}")
        record = FRAME.pack(time.time(), arbitration_id, FLAG_EXTENDED if extended else 0,
                            n, data)
        try:
            self._sock.send(record, socket.MSG_NOSIGNAL)
        except BlockingIOError:
            self.send(can.Message(arbitration_id=arbitration_id, data=data,
                                  is_extended_id=extended), timeout=0.01)
            return
        except OSError as exc:
            raise self._failure("send", exc) from exc
        self.frames_sent += 1

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        self._sock.close()

    def _select(self, *, write: bool, timeout: float | None) -> bool:
        """Wait until the socket is ready (readable, or writable), at most ``timeout``."""
        wait = None if timeout is None else max(0.0, timeout)
        try:
            ready = select.select([], [self._sock], [], wait)[1] if write else \
                select.select([self._sock], [], [], wait)[0]
        except (OSError, ValueError) as exc:
            raise can.CanOperationError(f"{self._channel}: select failed: {exc}") from exc
        return bool(ready)

    def _failure(self, what: str, exc: OSError) -> can.CanOperationError:
        if isinstance(exc, BrokenPipeError | ConnectionResetError):
            self.peer_closed = True
            return can.CanOperationError(f"{self._channel}: the other end closed the bus")
        return can.CanOperationError(f"{self._channel}: {what} failed: {exc}")

    def _check_open(self) -> None:
        if self._is_shutdown:
            raise can.CanOperationError(f"{self._channel}: the bus is shut down")


__all__ = ["FRAME", "IpcBus", "decode", "encode", "socket_pair"]
