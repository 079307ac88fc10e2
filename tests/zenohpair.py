"""Two real zenoh sessions on loopback, connected: one listens on a free port of
127.0.0.1, the other connects (multicast scouting off, as every session here)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import zenoh

from qdd_appliance.link.session import LinkConfig, open_session

from .delayproxy import free_port
from .waiting import wait_for

CONNECT_WITHIN_S = 10.0


@contextlib.contextmanager
def connected_sessions() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """(listener, connector), once each sees the other as a peer; closed at the end."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    with open_session(LinkConfig(listen=(ep,))) as a, \
            open_session(LinkConfig(connect=(ep,))) as b:
        wait_for(lambda: a.info.peers_zid() and b.info.peers_zid(), CONNECT_WITHIN_S,
                 "the two sessions to see each other as peers")
        yield a, b
