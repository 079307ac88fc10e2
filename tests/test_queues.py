"""drain(): what the loop, the link service and the event log empty their queues with."""

from __future__ import annotations

import queue

from qdd_appliance.queues import drain


def test_drain_empties_both_kinds_of_queue_in_order() -> None:
    for q in (queue.Queue[int](), queue.SimpleQueue[int]()):
        for k in range(5):
            q.put(k)
        assert list(drain(q)) == [0, 1, 2, 3, 4]
        assert list(drain(q)) == []


def test_items_put_while_draining_come_too() -> None:
    q: queue.SimpleQueue[int] = queue.SimpleQueue()
    q.put(1)
    got = []
    for item in drain(q):
        got.append(item)
        if item < 3:
            q.put(item + 1)
    assert got == [1, 2, 3]
