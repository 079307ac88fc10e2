"""The link security tests' PKI, logins and loopback helpers (tests/test_link_security_*.py).

Real zenoh sessions on 127.0.0.1, multicast scouting off, free ports. A refused
connector is opened in client mode, where zenoh fails at open instead of retrying in
the background, so refusals are immediate. Certificates come from ``tests/certs.py``
(the openssl CLI); those tests skip without it.
"""

from __future__ import annotations

import queue
import time
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh

from qdd_appliance.link import keys
from qdd_appliance.link.session import (
    LinkConfig,
    LinkSessionError,
    close_session,
    open_session,
)

from .certs import OPENSSL, Pem, make_ca, make_leaf
from .delayproxy import free_port
from .waiting import WAIT_S, wait_for, wait_matching

REPO = Path(__file__).resolve().parent.parent
ACL_EXAMPLE = REPO / "configs" / "link-acl.json5"
SECURE_SNIPPET = REPO / "configs" / "link-secure.toml"
QUIET_S = 0.5  # how long something denied must stay away, after what was allowed came
USERS = {"alice": "wonderland", "bob": "builder", "mallory": "evil"}  # mallory: not in the ACL
DEVICE = "bench"
K = keys.device_keys(DEVICE)

needs_openssl = pytest.mark.skipif(OPENSSL is None, reason="the openssl CLI is not installed")


class Pki:
    """A CA with an appliance and operator certificates, and a second, foreign CA."""

    def __init__(self, directory: Path) -> None:
        self.ca = make_ca(directory, "test-ca")
        self.appliance = make_leaf(directory, self.ca, "appliance")
        self.alice = make_leaf(directory, self.ca, "operator-alice")  # in the ACL example
        self.eve = make_leaf(directory, self.ca, "operator-eve")  # same CA, not in the ACL
        self.elsewhere = make_leaf(directory, self.ca, "elsewhere",
                                   san="DNS:elsewhere.example")
        self.other_ca = make_ca(directory, "other-ca")
        self.mallory = make_leaf(directory, self.other_ca, "operator-mallory")


@pytest.fixture(scope="module", name="pki")
def pki_fixture(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    if OPENSSL is None:
        pytest.skip("the openssl CLI is not installed")
    return Pki(tmp_path_factory.mktemp("pki"))


@pytest.fixture(scope="module", name="users_file")
def users_file_fixture(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("auth") / "link-users"
    path.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    return str(path)


# -- helpers -------------------------------------------------------------------------

def tls_listener(pki: Pki, cert: Pem | None = None, **kw: object) -> LinkConfig:
    cert = cert or pki.appliance
    return LinkConfig(listen=(f"tls/127.0.0.1:{free_port()}",), tls_root_ca=pki.ca.cert,
                      tls_cert=cert.cert, tls_key=cert.key, **kw)  # type: ignore[arg-type]


def connector(listener: LinkConfig, *, host: str = "127.0.0.1", **kw: object) -> LinkConfig:
    """A peer that dials the listener's endpoint (optionally by another host name)."""
    proto, _, addr = listener.listen[0].partition("/")
    port = addr.rpartition(":")[2]
    return LinkConfig(connect=(f"{proto}/{host}:{port}",), **kw)  # type: ignore[arg-type]


def wait_peers(*sessions: zenoh.Session) -> None:
    wait_for(lambda: all(s.info.peers_zid() for s in sessions), WAIT_S,
             "the sessions to connect")


def exchange(sender: zenoh.Session, receiver: zenoh.Session) -> bytes:
    """Publish one sample on a telemetry key and return what the receiver got."""
    got: queue.Queue[zenoh.Sample] = queue.Queue()
    sub = receiver.declare_subscriber(K.telemetry("HEARTBEAT"), got.put)
    pub = sender.declare_publisher(K.telemetry("HEARTBEAT"))
    try:
        wait_matching(pub)
        pub.put(b"\xfd sample")
        return got.get(timeout=WAIT_S).payload.to_bytes()
    finally:
        pub.undeclare()  # type: ignore[no-untyped-call]
        sub.undeclare()  # type: ignore[no-untyped-call]


def connects_and_exchanges(listener: LinkConfig, conn: LinkConfig) -> None:
    with open_session(listener) as a, open_session(conn) as b:
        wait_peers(a, b)
        assert exchange(a, b) == b"\xfd sample"


def refused(listener: LinkConfig, conn: LinkConfig) -> str:
    """The error of a client-mode connector the listener turns away."""
    with open_session(listener):
        t0 = time.monotonic()
        with pytest.raises(LinkSessionError, match="Unable to connect") as e:
            close_session(open_session(replace(conn, mode="client")))
        assert time.monotonic() - t0 < 3.0
    return str(e.value)


def drained(q: queue.Queue[zenoh.Sample]) -> list[tuple[str, bytes]]:
    out: list[tuple[str, bytes]] = []
    while True:
        try:
            s = q.get_nowait()
        except queue.Empty:
            return out
        out.append((str(s.key_expr), s.payload.to_bytes()))
