"""Real-time scheduling for the control loop's thread: SCHED_FIFO and CPU pinning.

On the Pi, systemd starts the service SCHED_FIFO on core 3 (systemd/qdd-appliance.service).
From a terminal, ``qdd run`` asks the same for the control loop's thread where the OS
permits it (root, or an ``rtprio`` limit), and keeps the default scheduler otherwise;
it says which. Without it, a busy desktop or a second process on the loop's core
delays wake-ups by milliseconds, and the deadline interlock trips.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

LOOP_PRIORITY = 20  # the control loop's SCHED_FIFO priority when it asks for itself
PLANT_PRIORITY = 10  # the virtual plant's process: below the loop


def realtime_priority(priority: int, pid: int = 0) -> bool:
    """SCHED_FIFO for the calling thread (or ``pid``) where the OS allows it."""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return False
    return True


def ensure_realtime(priority: int = LOOP_PRIORITY) -> str:
    """The calling thread real-time if it is not already; a description of its scheduler."""
    try:
        policy = os.sched_getscheduler(0)
    except (OSError, AttributeError):
        return "default scheduler (no SCHED_FIFO on this OS)"
    if policy in (os.SCHED_FIFO, os.SCHED_RR):
        return f"SCHED_FIFO/RR {os.sched_getparam(0).sched_priority} (inherited)"
    if realtime_priority(priority):
        return f"SCHED_FIFO {priority}"
    return "default scheduler (SCHED_FIFO not permitted: run under systemd, or with rtprio)"


@contextmanager
def realtime_for(priority: int) -> Iterator[bool]:
    """The calling thread SCHED_FIFO at ``priority`` for the block, where the OS allows it
    (yields whether it is), then back to the policy it had."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except (OSError, AttributeError):
        yield False
        return
    raised = realtime_priority(priority)
    try:
        yield raised
    finally:
        if raised:
            os.sched_setscheduler(0, policy, param)


def split_cpus() -> tuple[set[int], set[int]] | None:
    """(the control loop's CPU, the other CPUs), or None on one CPU."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        return None
    return ({cpus[-1]}, set(cpus[:-1])) if len(cpus) > 1 else None


@contextmanager
def on_cpus(cpus: set[int] | None) -> Iterator[None]:
    """The calling thread on ``cpus`` for the block (None: unchanged)."""
    if cpus is None:
        yield
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cpus)
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


__all__ = ["LOOP_PRIORITY", "PLANT_PRIORITY", "ensure_realtime", "on_cpus", "realtime_for",
           "realtime_priority", "split_cpus"]
