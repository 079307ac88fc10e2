"""The two ends of a record channel between the appliance's process and the plant's: one
fixed-size record per ``SOCK_SEQPACKET`` datagram (:func:`~.ipcbus.socket_pair`).

Neither end ever blocks or raises on the other's behalf: :class:`DatagramSender` drops a
record the full buffer (or a gone peer) cannot take and counts it;
:class:`DatagramReceiver` returns what has come, counts a datagram of the wrong size as
malformed and skips it, and goes quiet once the peer has closed. The FT300's samples
(:mod:`.ipcforce`) and the centring's requests (:mod:`.ipcarm`) are records on it.
"""

from __future__ import annotations

import select
import socket


class DatagramSender:
    """Sends records, never blocks."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self._sock = sock
        self.sent = 0
        self.dropped = 0  # the buffer was full, or the peer gone
        self.peer_closed = False

    def send_record(self, record: bytes) -> bool:
        """Whether ``record`` went (counted either way)."""
        if self.peer_closed:
            self.dropped += 1
            return False
        try:
            self._sock.send(record, socket.MSG_NOSIGNAL)
        except BlockingIOError:
            self.dropped += 1
            return False
        except OSError:  # the peer is gone: nobody to send to
            self.peer_closed = True
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self._sock.close()


class DatagramReceiver:
    """Receives the records of ``size`` bytes waiting, never blocks."""

    def __init__(self, sock: socket.socket, size: int) -> None:
        sock.setblocking(False)
        self._sock, self._size = sock, size
        # most calls find nothing (the FT300 samples at 100 Hz, a request comes a few
        # times a second), and a recv that finds nothing raises, which costs twice a
        # poll: so poll first (a closed peer polls ready, and its recv says so)
        self._poller = select.poll()
        self._poller.register(sock, select.POLLIN)
        self.received = 0
        self.malformed = 0
        self.peer_closed = False

    def records(self) -> list[bytes]:
        """Every record received since the last call."""
        out: list[bytes] = []
        ready = self._poller.poll
        while not self.peer_closed and ready(0):
            try:
                record = self._sock.recv(self._size + 1)
            except BlockingIOError:
                break
            except OSError:
                self.peer_closed = True
                break
            if not record:
                self.peer_closed = True
                break
            if len(record) != self._size:
                self.malformed += 1
                continue
            out.append(record)
        self.received += len(out)
        return out

    def close(self) -> None:
        self._sock.close()


__all__ = ["DatagramReceiver", "DatagramSender"]
