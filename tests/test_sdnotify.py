"""sd_notify against a real AF_UNIX datagram socket standing in for systemd."""

from __future__ import annotations

import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from qdd_appliance.app.sdnotify import Notifier, NotifyError


@pytest.fixture
def systemd_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = tmp_path / "notify"
    sock.bind(str(path))
    sock.settimeout(2.0)
    yield sock, str(path)
    sock.close()


def test_each_message_arrives_exactly(systemd_socket: tuple[socket.socket, str],
                                      monkeypatch: pytest.MonkeyPatch) -> None:
    sock, path = systemd_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    with Notifier.from_env() as n:
        assert n.enabled
        assert n.ready() and n.status("contact F=5.02 N") and n.watchdog() and n.stopping()
        got = [sock.recv(4096) for _ in range(4)]
    assert got == [b"READY=1", b"STATUS=contact F=5.02 N", b"WATCHDOG=1", b"STOPPING=1"]
    assert n.sent == 4


def test_status_cannot_inject_other_assignments(
        systemd_socket: tuple[socket.socket, str]) -> None:
    sock, path = systemd_socket
    with Notifier.from_env({"NOTIFY_SOCKET": path}) as n:
        n.status("tripped\nREADY=1")
        assert sock.recv(4096) == b"STATUS=tripped READY=1"


def test_abstract_socket_names_work() -> None:
    name = f"qdd-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(2.0)
    try:
        with Notifier.from_env({"NOTIFY_SOCKET": "@" + name}) as n:
            assert n.address == b"\0" + name.encode()
            n.ready()
        assert sock.recv(4096) == b"READY=1"
    finally:
        sock.close()


def test_inert_without_notify_socket(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    n = Notifier.from_env()
    assert not n.enabled
    assert not any([n.ready(), n.status("x"), n.watchdog(), n.stopping()])
    assert n.watchdog_interval() is None and n.sent == 0
    n.close()


def test_watchdog_interval_is_half_of_watchdog_usec() -> None:
    env = {"NOTIFY_SOCKET": "/run/systemd/notify", "WATCHDOG_USEC": "2000000"}
    assert Notifier.from_env(env).watchdog_interval() == 1.0
    env["WATCHDOG_PID"] = str(os.getpid())
    assert Notifier.from_env(env).watchdog_interval() == 1.0
    env["WATCHDOG_PID"] = str(os.getpid() + 1)  # meant for another process
    assert Notifier.from_env(env).watchdog_interval() is None
    assert Notifier.from_env({"NOTIFY_SOCKET": "/x"}).watchdog_interval() is None


@pytest.mark.parametrize(("env", "names"), [
    ({"NOTIFY_SOCKET": "relative/path"}, "NOTIFY_SOCKET='relative/path'"),
    ({"NOTIFY_SOCKET": "@"}, "NOTIFY_SOCKET='@'"),
    ({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "2s"}, "WATCHDOG_USEC='2s'"),
    ({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "0"}, "WATCHDOG_USEC='0'"),
    ({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "1", "WATCHDOG_PID": "me"}, "WATCHDOG_PID='me'"),
])
def test_malformed_environment_is_named(env: dict[str, str], names: str) -> None:
    with pytest.raises(NotifyError) as info:
        Notifier.from_env(env)
    assert names in str(info.value)


def test_a_missing_socket_raises_naming_it(tmp_path: Path) -> None:
    path = str(tmp_path / "gone")
    with Notifier.from_env({"NOTIFY_SOCKET": path}) as n, \
            pytest.raises(NotifyError, match=r"READY.*gone"):
        n.ready()


def test_a_full_queue_drops_instead_of_blocking(
        systemd_socket: tuple[socket.socket, str]) -> None:
    _, path = systemd_socket  # never read: its queue fills up
    with Notifier.from_env({"NOTIFY_SOCKET": path}) as n:
        results = [n.status("x" * 1000) for _ in range(5000)]
    assert not results[-1] and n.dropped > 0 and n.sent + n.dropped == 5000
