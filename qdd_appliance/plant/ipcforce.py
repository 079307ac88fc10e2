"""The virtual FT300's samples from the plant's process to the appliance's.

A second ``AF_UNIX`` / ``SOCK_SEQPACKET`` pair (:func:`~.ipcbus.socket_pair`) carries
one :class:`~.ft300.ForceSample` per datagram (:data:`SAMPLE`, 24 bytes), stamped by
the plant on the host's monotonic clock (both processes read the same
``time.monotonic``). :class:`ForceSender` is the plant's end; :class:`IpcForceSource`
is the appliance's force source (``poll()``, like the FT300 driver).

Neither end ever blocks or raises on the other's behalf (:mod:`.datagrams`): a full
buffer drops the sample (counted), as a sensor's FIFO overruns, and a closed plant makes
``poll()`` return nothing, which the appliance's FT300-dropout interlock sees as a
silent sensor.
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterable

from ..hardware.forcesample import ForceSample
from .datagrams import DatagramReceiver, DatagramSender

#: t_measured (s), t_available (s), force (N), all f64
SAMPLE = struct.Struct("<ddd")


class ForceSender(DatagramSender):
    """The plant's end: sends samples, never blocks."""

    def send(self, samples: Iterable[ForceSample]) -> None:
        for s in samples:
            self.send_record(SAMPLE.pack(s.t_measured, s.t_available, s.force_n))


class IpcForceSource(DatagramReceiver):
    """The appliance's end: ``poll()`` returns every sample received since the last."""

    def __init__(self, sock: socket.socket) -> None:
        super().__init__(sock, SAMPLE.size)

    def poll(self) -> list[ForceSample]:
        if not (self.peer_closed or self._poller.poll(0)):  # the tick's usual case: none
            return []
        return [ForceSample(*SAMPLE.unpack(r)) for r in self.records()]


__all__ = ["SAMPLE", "ForceSender", "IpcForceSource"]
