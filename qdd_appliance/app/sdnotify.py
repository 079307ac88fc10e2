"""The systemd notify protocol (sd_notify) without dependencies.

Under ``Type=notify`` systemd passes ``NOTIFY_SOCKET``: a filesystem path or, when
it starts with ``@``, an abstract socket name. Each message is one datagram of
``KEY=VALUE`` lines. With ``WatchdogSec=`` set, systemd also passes
``WATCHDOG_USEC`` (and ``WATCHDOG_PID``, the process it is meant for) and kills
the service when no ``WATCHDOG=1`` arrives within that time.

Without ``NOTIFY_SOCKET`` (run by hand, in tests) a :class:`Notifier` is inert:
every call does nothing. Sends never block the caller: the socket is
non-blocking, and a message that finds systemd's queue full is dropped and
counted. Any other send failure raises :class:`NotifyError`.
"""

from __future__ import annotations

import errno
import os
import socket
from collections.abc import Mapping

from ..errors import QddError


class NotifyError(QddError):
    """NOTIFY_SOCKET or WATCHDOG_USEC is malformed, or a notification could not be sent."""

    code = "sd-notify"


def _address(value: str) -> bytes:
    if value.startswith("@"):  # abstract namespace: a leading NUL byte
        if len(value) < 2:
            raise NotifyError("NOTIFY_SOCKET='@' names no abstract socket")
        return b"\0" + os.fsencode(value[1:])
    if value.startswith("/"):
        return os.fsencode(value)
    raise NotifyError(f"NOTIFY_SOCKET={value!r} is neither an absolute path nor an "
                      f"'@' abstract socket name")


def _watchdog_usec(env: Mapping[str, str], pid: int) -> int | None:
    raw = env.get("WATCHDOG_USEC")
    if raw is None or raw == "":
        return None
    owner = env.get("WATCHDOG_PID", "")
    if owner:
        if not owner.isdigit():
            raise NotifyError(f"WATCHDOG_PID={owner!r} is not a process id")
        if int(owner) != pid:  # meant for another process (we were forked or exec'd)
            return None
    if not raw.isdigit() or int(raw) == 0:
        raise NotifyError(f"WATCHDOG_USEC={raw!r} is not a positive number of microseconds")
    return int(raw)


class Notifier:
    """One service's channel to systemd. Inert when ``address`` is None."""

    def __init__(self, address: bytes | None, *, watchdog_usec: int | None = None) -> None:
        self.address = address
        self.watchdog_usec = watchdog_usec
        self.sent = 0
        self.dropped = 0  # systemd's queue was full: nothing was waited for
        self._sock: socket.socket | None = None

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, *, pid: int | None = None) -> Notifier:
        """Read NOTIFY_SOCKET, WATCHDOG_USEC and WATCHDOG_PID (default: ``os.environ``)."""
        env = os.environ if env is None else env
        pid = os.getpid() if pid is None else pid
        raw = env.get("NOTIFY_SOCKET", "")
        address = _address(raw) if raw else None
        return cls(address, watchdog_usec=_watchdog_usec(env, pid))

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def watchdog_interval(self) -> float | None:
        """How often to call :meth:`watchdog`: half of WATCHDOG_USEC, in seconds; or None."""
        if self.watchdog_usec is None:
            return None
        return self.watchdog_usec / 2e6

    def ready(self) -> bool:
        return self.notify("READY=1")

    def status(self, text: str) -> bool:
        """A one-line status for ``systemctl status`` (newlines become spaces)."""
        return self.notify("STATUS=" + " ".join(text.splitlines()))

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def notify(self, message: str) -> bool:
        """Send one datagram. False when inert or dropped (queue full); raises on failure."""
        if self.address is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            self._sock.sendto(message.encode(), self.address)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                self.dropped += 1
                return False
            where = self.address.replace(b"\0", b"@", 1).decode(errors="replace")
            raise NotifyError(f"cannot send {message.split('=')[0]} to NOTIFY_SOCKET "
                              f"{where!r}: {exc}") from exc
        self.sent += 1
        return True

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
