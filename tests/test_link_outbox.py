"""The outbox: offer() never blocks, drops are counted, frames arrive in order over zenoh."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh
import zenoh.ext

from qdd_appliance.errors import ConfigError
from qdd_appliance.link import keys
from qdd_appliance.link.outbox import (
    RELIABLE_QOS,
    TELEMETRY_QOS,
    Outbox,
    Qos,
    qos_for_key,
)

from .waiting import WAIT_S, wait_for, wait_visible
from .zenohpair import connected_sessions

K = keys.device_keys("bench")


@dataclass
class Pair:
    appliance: zenoh.Session
    operator: zenoh.Session


@pytest.fixture
def pair() -> Iterator[Pair]:
    with connected_sessions() as (a, b):
        yield Pair(a, b)


def test_qos_follows_the_key() -> None:
    assert qos_for_key(K.telemetry("HEARTBEAT")) == TELEMETRY_QOS
    assert TELEMETRY_QOS.congestion_control == zenoh.CongestionControl.DROP
    assert qos_for_key(K.ack) == RELIABLE_QOS
    assert RELIABLE_QOS.congestion_control == zenoh.CongestionControl.BLOCK
    assert RELIABLE_QOS.priority == zenoh.Priority.INTERACTIVE_HIGH
    events = qos_for_key(K.events, events_history=4)
    assert events.history == 4 and events.priority == zenoh.Priority.INTERACTIVE_HIGH


def test_capacity_must_be_positive(pair: Pair) -> None:
    with pytest.raises(ConfigError, match=r"link\.outbox_capacity"):
        Outbox(pair.appliance, capacity=0)


def test_offer_never_blocks_while_the_publisher_is_stalled(pair: Pair) -> None:
    box = Outbox(pair.appliance, capacity=8)  # not started: nothing drains it
    hb, state = K.telemetry("HEARTBEAT"), K.telemetry("QDD_PROBE_STATE")
    worst = 0.0
    results = []
    for i in range(100):
        t = time.perf_counter()
        results.append(box.offer(hb if i % 2 else state, bytes([i])))
        worst = max(worst, time.perf_counter() - t)
    assert results == [True] * 8 + [False] * 92
    assert worst < 0.05, f"offer took {worst * 1e3:.2f} ms"
    s = box.stats()
    assert (s.offered, s.dropped, s.pending, s.published) == (100, 92, 8, 0)
    assert s.dropped_by_key == {hb: 46, state: 46}
    assert box.stop()  # never started: nothing to join


def test_frames_arrive_in_order_and_stop_is_prompt(pair: Pair) -> None:
    key = K.telemetry("QDD_PROBE_STATE")
    got: queue.Queue[zenoh.Sample] = queue.Queue()
    sub = pair.operator.declare_subscriber(keys.telemetry_monitor(), got.put)
    wait_visible(pair.appliance, key)
    n = 500
    box = Outbox(pair.appliance, capacity=n)
    frames = [i.to_bytes(4, "little") for i in range(n)]
    with box:
        for f in frames:
            assert box.offer(key, f)
        received = [got.get(timeout=WAIT_S) for _ in range(n)]
        assert [s.payload.to_bytes() for s in received] == frames
        assert str(received[0].encoding) == keys.MAVLINK_ENCODING
        s = box.stats()
        assert (s.offered, s.published, s.dropped, s.publish_errors, s.pending) == (
            n, n, 0, 0, 0)
        t = time.monotonic()
        assert box.stop()
        assert time.monotonic() - t < 0.5
        assert not box.running
    sub.undeclare()


def test_publisher_thread_wakes_promptly_when_idle(pair: Pair) -> None:
    key = K.ack
    got: queue.Queue[float] = queue.Queue()
    sub = pair.operator.declare_subscriber(key, lambda s: got.put(time.monotonic()))
    wait_visible(pair.appliance, key)
    with Outbox(pair.appliance) as box:
        time.sleep(0.3)  # not a wait: the thread is to be idle on its condition for a while
        t = time.monotonic()
        assert box.offer(key, b"ack")
        assert got.get(timeout=WAIT_S) - t < 0.5
    sub.undeclare()


def test_offers_from_several_threads_are_all_counted(pair: Pair) -> None:
    box = Outbox(pair.appliance, capacity=50)
    key = K.telemetry("HEARTBEAT")

    def produce() -> None:
        for _ in range(100):
            box.offer(key, b"x")

    threads = [threading.Thread(target=produce) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    s = box.stats()
    assert (s.offered, s.pending, s.dropped) == (400, 50, 350)
    assert s.dropped_by_key == {key: 350}


def test_stop_abandons_queued_frames_and_counts_them(pair: Pair) -> None:
    entered, release = threading.Event(), threading.Event()

    def slow_qos(key: str) -> Qos:  # stalls the publisher thread on its first declaration
        entered.set()
        release.wait(WAIT_S)
        return qos_for_key(key)

    key = K.telemetry("HEARTBEAT")
    box = Outbox(pair.appliance, capacity=10, qos=slow_qos)
    box.start()
    assert box.offer(key, b"first")
    assert entered.wait(WAIT_S)  # the thread holds "first" and is stalled
    results = [box.offer(key, bytes([i])) for i in range(14)]
    assert results == [True] * 10 + [False] * 4  # offer did not wait for the stalled thread
    s = box.stats()
    assert (s.pending, s.dropped) == (11, 4)
    assert not box.stop(timeout=0.05)  # asks the thread to stop; it is still stalled
    release.set()
    assert box.stop()  # it published the frame in hand, then stopped
    s = box.stats()
    assert not box.running
    assert (s.published, s.abandoned, s.pending) == (1, 10, 0)
    assert s.offered == s.published + s.dropped + s.publish_errors + s.pending + s.abandoned


def test_events_have_history_for_late_joiners(pair: Pair) -> None:
    with Outbox(pair.appliance) as box:
        for i in range(3):
            assert box.offer(K.events, f"event {i}".encode())
        wait_for(lambda: box.stats().published >= 3, what=lambda: f"3 published: {box.stats()}")
        got: queue.Queue[bytes] = queue.Queue()
        late = zenoh.ext.declare_advanced_subscriber(
            pair.operator, K.events, lambda s: got.put(s.payload.to_bytes()),
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=16))
        try:
            assert [got.get(timeout=WAIT_S) for _ in range(3)] == [
                b"event 0", b"event 1", b"event 2"]
        finally:
            late.undeclare()  # before the session closes, or close hangs
