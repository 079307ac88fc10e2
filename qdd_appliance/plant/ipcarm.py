"""The travel centring's requests from the appliance's process to the plant's, where the
simulated arm (:mod:`.centringarm`) honours them as a real arm's controller would.

A third ``AF_UNIX`` / ``SOCK_SEQPACKET`` pair (:func:`~.ipcbus.socket_pair`) carries one
request per datagram (:data:`REQUEST`, 13 bytes): its seq, signed distance (m) and
urgency, the values the appliance publishes on the link (no link imported here). The
arm stamps each with the plant's time as it takes it: it acts ``delay_s`` after that.

As for the FT300's samples (:mod:`.datagrams`): neither end blocks or raises on the
other's behalf. A full buffer drops the request (counted; the appliance repeats a
correction a few times a second while it lasts), as does a request that is not one (a
non-finite distance, a seq or urgency out of the record's range); a malformed datagram
is counted and skipped, a closed peer goes quiet.
"""

from __future__ import annotations

import math
import socket
import struct
from typing import NamedTuple

from .datagrams import DatagramReceiver, DatagramSender

#: seq (u32), distance (m, f64), urgency (u8)
REQUEST = struct.Struct("<IdB")


class ArmRequest(NamedTuple):
    seq: int
    distance_m: float
    urgency: int


class ArmRequestSender(DatagramSender):
    """The appliance's end: :meth:`send` never blocks (called on the loop's thread)."""

    def send(self, seq: int, distance_m: float, urgency: int) -> None:
        if 0 <= seq <= 0xFFFF_FFFF and 0 <= urgency <= 0xFF and math.isfinite(distance_m):
            self.send_record(REQUEST.pack(seq, distance_m, urgency))
        else:
            self.dropped += 1


class ArmRequestReceiver(DatagramReceiver):
    """The plant's end: :meth:`poll` returns every request received since the last."""

    def __init__(self, sock: socket.socket) -> None:
        super().__init__(sock, REQUEST.size)

    def poll(self) -> list[ArmRequest]:
        return [ArmRequest(*REQUEST.unpack(r)) for r in self.records()]


__all__ = ["REQUEST", "ArmRequest", "ArmRequestReceiver", "ArmRequestSender"]
