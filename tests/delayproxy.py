"""A TCP proxy on 127.0.0.1 that delays every byte by a fixed one-way time.

:class:`DelayProxy` listens on a free loopback port and forwards each accepted
connection to ``127.0.0.1:target_port``. Every chunk read from either side is
stamped with the clock and written to the other side ``delay_s`` later, in the
order it was read, so each direction is a FIFO pipe with a constant latency
(the round trip is twice ``delay_s``). An end of stream is delayed the same
way. The TCP handshake itself is not delayed: the proxy accepts at once and
connects upstream at once, as a local router would.

Threads: one acceptor, and per connection one reader and one writer for each
direction. :meth:`DelayProxy.stop` shuts every socket down, which severs the
links at once (both zenoh peers see a local TCP close, not a delayed one).

:func:`free_port` picks a loopback port for a zenoh listener. With ``speed`` (clock
seconds per wall second) the delay is in the units of ``clock``: a
:class:`ScaledClock` at ``speed`` 20 makes a 30 s one-way link of 1.5 s of wall time,
for tests of 20-60 s links in simulated time (every application clock on both sides
must then be the same scaled clock; zenoh's own timers stay in wall time).

Usage::

    with DelayProxy(target_port, delay_s=3.0) as proxy:
        connect_to(proxy.port)
"""

from __future__ import annotations

import contextlib
import queue
import socket
import threading
import time
from collections.abc import Callable
from types import TracebackType

from qdd_appliance.bench.linkedrig import free_port as free_port  # re-exported

_CHUNK = 65536
_POLL_S = 0.1


class ScaledClock:
    """Simulated time running ``speed`` times faster than the wall: :meth:`monotonic`
    from 0, :meth:`wall` from the Unix time at creation."""

    def __init__(self, speed: float) -> None:
        self.speed = speed
        self._m0, self._unix0 = time.monotonic(), time.time()

    def monotonic(self) -> float:
        return (time.monotonic() - self._m0) * self.speed

    def wall(self) -> float:
        return self._unix0 + self.monotonic()


class DelayProxy:
    """Forwards ``127.0.0.1:port`` to ``127.0.0.1:target_port`` with a one-way delay."""

    def __init__(self, target_port: int, delay_s: float, *,
                 clock: Callable[[], float] = time.monotonic, speed: float = 1.0) -> None:
        self.target_port = target_port
        self.delay_s = delay_s
        self._clock = clock
        self._speed = speed  # clock seconds per wall second
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._sockets: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(_POLL_S)
        self.port: int = self._listener.getsockname()[1]
        self.connections = 0

    def __enter__(self) -> DelayProxy:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None,
                 exc: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()

    def start(self) -> None:
        self._spawn(self._accept_loop, "delayproxy-accept")

    def stop(self, timeout: float = 2.0) -> None:
        """Sever every connection now and join the threads."""
        self._stop.set()
        self._listener.close()  # first: a reconnect is refused, not left half-open
        with self._lock:
            sockets = list(self._sockets)
        for s in sockets:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
        deadline = time.monotonic() + timeout
        for t in list(self._threads):
            t.join(max(0.0, deadline - time.monotonic()))
        for s in sockets:
            s.close()

    def _spawn(self, target: Callable[[], None], name: str) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(t)
        t.start()

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port))
            except OSError:
                client.close()
                continue
            with self._lock:
                self._sockets += [client, upstream]
                self.connections += 1
            self._pipe(client, upstream, "up")
            self._pipe(upstream, client, "down")

    def _pipe(self, src: socket.socket, dst: socket.socket, name: str) -> None:
        chunks: queue.Queue[tuple[float, bytes]] = queue.Queue()
        self._spawn(lambda: self._read(src, chunks), f"delayproxy-read-{name}")
        self._spawn(lambda: self._write(dst, chunks), f"delayproxy-write-{name}")

    def _read(self, src: socket.socket, chunks: queue.Queue[tuple[float, bytes]]) -> None:
        while True:
            try:
                data = src.recv(_CHUNK)
            except OSError:
                data = b""
            chunks.put((self._clock() + self.delay_s, data))
            if not data:
                return

    def _write(self, dst: socket.socket, chunks: queue.Queue[tuple[float, bytes]]) -> None:
        while not self._stop.is_set():
            try:
                release, data = chunks.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            wait = release - self._clock()
            if wait > 0 and self._stop.wait(wait / self._speed):
                return
            try:
                if not data:
                    dst.shutdown(socket.SHUT_WR)
                    return
                dst.sendall(data)
            except OSError:
                return
