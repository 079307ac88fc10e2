"""The virtual FT300's samples from the plant's process to the appliance's.

A second ``AF_UNIX`` / ``SOCK_SEQPACKET`` pair (:func:`~.ipcbus.socket_pair`) carries
one :class:`~.ft300.ForceSample` per datagram (:data:`SAMPLE`, 24 bytes), stamped by
the plant on the host's monotonic clock (both processes read the same
``time.monotonic``). :class:`ForceSender` is the plant's end; :class:`IpcForceSource`
is the appliance's force source (``poll()``, like the FT300 driver).

Neither end ever blocks or raises on the other's behalf: a full buffer drops the
sample (counted), as a sensor's FIFO overruns, and a closed plant makes ``poll()``
return nothing, which the appliance's FT300-dropout interlock sees as a silent sensor.
"""

from __future__ import annotations

import select
import socket
import struct
from collections.abc import Iterable

from ..hardware.forcesample import ForceSample

#: t_measured (s), t_available (s), force (N), all f64
SAMPLE = struct.Struct("<ddd")


class ForceSender:
    """The plant's end: sends samples, never blocks."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self._sock = sock
        self.sent = 0
        self.dropped = 0  # the buffer was full
        self.peer_closed = False

    def send(self, samples: Iterable[ForceSample]) -> None:
        for s in samples:
            if self.peer_closed:
                self.dropped += 1
                continue
            try:
                self._sock.send(SAMPLE.pack(s.t_measured, s.t_available, s.force_n),
                                socket.MSG_NOSIGNAL)
            except BlockingIOError:
                self.dropped += 1
            except OSError:  # the appliance is gone: nobody to send to
                self.peer_closed = True
                self.dropped += 1
            else:
                self.sent += 1

    def close(self) -> None:
        self._sock.close()


class IpcForceSource:
    """The appliance's end: ``poll()`` returns every sample received since the last."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self._sock = sock
        # the FT300 samples at 100 Hz: most ticks find nothing, and a recv that finds
        # nothing raises, which costs twice a poll: so poll first
        self._poller = select.poll()
        self._poller.register(sock, select.POLLIN)
        self.received = 0
        self.malformed = 0
        self.peer_closed = False

    def poll(self) -> list[ForceSample]:
        out: list[ForceSample] = []
        ready = self._poller.poll
        while not self.peer_closed and ready(0):
            try:
                record = self._sock.recv(SAMPLE.size + 1)
            except BlockingIOError:
                break
            except OSError:
                self.peer_closed = True
                break
            if not record:
                self.peer_closed = True
                break
            if len(record) != SAMPLE.size:
                self.malformed += 1
                continue
            out.append(ForceSample(*SAMPLE.unpack(record)))
        self.received += len(out)
        return out

    def close(self) -> None:
        self._sock.close()


__all__ = ["SAMPLE", "ForceSender", "IpcForceSource"]
