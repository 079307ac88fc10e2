"""Sessions through a 3 s one-way delay: the high-latency profile forms, the normal one does not.

Both pairs (a listener, a delay proxy, a connector) start together in one module
fixture, so the two halves share one ~14 s wait. A traffic thread puts the
send time on each listener every 0.5 s and notes when each connector first
sees its peer; the connector's subscriber notes arrivals.

At 3 s one way the open handshake (about two round trips) takes ~12 s. With
the normal profile the connector gives up at its 10 s open timeout and
retries, forever; with the high-latency profile (60 s) it forms at ~12 s.

Close order (reliable in every run here; the fixture and :func:`_close`):
undeclare the subscribers (local), stop the proxy (its listening socket
first, so a reconnect is refused instead of hanging in a half-open handshake,
then every link is severed), then close the connector and the listener, which
are then local and take ~0.1 s. Closing a connector whose handshake is in
flight waits for that handshake to time out: 8 s with the normal profile;
with the high-latency profile (60 s) a reconnect left half-open by a proxy
that still accepted made ``close()`` raise ``close operation timed out`` and
the process abort in a PyO3 panic. Closing both sessions before the proxy,
on a formed session at 3 s, also worked (~0.1 s).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest
import zenoh

from qdd_appliance.link import keys
from qdd_appliance.link.session import LinkConfig, Profile, open_session

from .delayproxy import DelayProxy, free_port

DELAY_S = 3.0
FORM_WITHIN_S = 40.0
NEGATIVE_WINDOW_S = 14.0  # past the first 10 s open attempt, its retry, and the ~12 s handshake
KEY = keys.device_keys("far").telemetry("HEARTBEAT")


@dataclass
class DelayedPair:
    profile: Profile
    proxy: DelayProxy
    listener: zenoh.Session
    connector: zenoh.Session
    arrivals: queue.Queue[tuple[float, float]] = field(default_factory=queue.Queue)
    formed_at: float | None = None  # seconds after the start, seen by the connector
    formed: threading.Event = field(default_factory=threading.Event)  # set with formed_at


@dataclass
class Scene:
    started: float
    pairs: dict[str, DelayedPair]


def _open_pair(profile: Profile, stack: list[object]) -> DelayedPair:
    port = free_port()
    listener = open_session(LinkConfig(listen=(f"tcp/127.0.0.1:{port}",), profile=profile))
    stack.append(listener)
    proxy = DelayProxy(port, DELAY_S)
    proxy.start()
    stack.append(proxy)
    connector = open_session(LinkConfig(connect=(f"tcp/127.0.0.1:{proxy.port}",),
                                        profile=profile))
    stack.append(connector)
    return DelayedPair(profile, proxy, listener, connector)


def _traffic(scene: Scene, stop: threading.Event) -> None:
    while not stop.wait(0.25):
        elapsed = time.monotonic() - scene.started
        for p in scene.pairs.values():
            if p.formed_at is None and p.connector.info.peers_zid():
                p.formed_at = elapsed
                p.formed.set()
            if int(elapsed * 4) % 2 == 0:
                p.listener.put(KEY, repr(time.monotonic()).encode())


def _close(stack: list[object]) -> None:
    """Proxies first, then sessions (connector before listener): see the module doc."""
    for obj in stack:
        if isinstance(obj, DelayProxy):
            obj.stop()
    for obj in reversed(stack):
        if isinstance(obj, zenoh.Session):
            obj.close()


@pytest.fixture(scope="module")
def scene() -> Iterator[Scene]:
    stack: list[object] = []
    subs: list[zenoh.Subscriber[None]] = []
    stop = threading.Event()
    traffic: threading.Thread | None = None
    try:
        started = time.monotonic()
        pairs = {p: _open_pair(p, stack) for p in ("high-latency", "normal")}
        for p in pairs.values():
            q = p.arrivals
            subs.append(p.connector.declare_subscriber(
                KEY, lambda s, q=q: q.put((time.monotonic(),
                                           float(s.payload.to_bytes().decode())))))
        s = Scene(started, pairs)
        traffic = threading.Thread(target=_traffic, args=(s, stop), daemon=True)
        traffic.start()
        yield s
    finally:
        stop.set()
        if traffic is not None:
            traffic.join(5.0)
        for sub in subs:
            sub.undeclare()
        _close(stack)


def _left(scene: Scene, seconds: float) -> float:
    """What is left of the first ``seconds`` after the scene started."""
    return max(0.0, scene.started + seconds - time.monotonic())


def test_high_latency_profile_forms_and_delivers_with_the_delay(scene: Scene) -> None:
    pair = scene.pairs["high-latency"]
    assert pair.formed.wait(_left(scene, FORM_WITHIN_S)), f"no session within {FORM_WITHIN_S} s"
    assert pair.formed_at is not None
    assert pair.formed_at >= 2 * DELAY_S  # the handshake crossed the delayed link
    arrived, sent = pair.arrivals.get(timeout=_left(scene, FORM_WITHIN_S))
    latency = arrived - sent
    print(f"high-latency: formed at {pair.formed_at:.2f} s, latency {latency:.3f} s")
    assert DELAY_S <= latency < DELAY_S + 2.0, f"latency {latency:.2f} s"


def test_normal_profile_does_not_form_through_the_delay(scene: Scene) -> None:
    pair = scene.pairs["normal"]
    # bounded: what must not happen within the window
    assert not pair.formed.wait(_left(scene, NEGATIVE_WINDOW_S)), \
        f"a session formed at {pair.formed_at:.1f} s"
    assert pair.arrivals.empty()
    assert pair.proxy.connections >= 2  # the first attempt timed out, and it retried
    print(f"normal: no session after {NEGATIVE_WINDOW_S} s, {pair.proxy.connections} attempts")
