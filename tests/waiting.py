"""Waiting in tests on what is to happen, never for a fixed time.

:func:`wait_for` polls a condition until it holds, or fails naming what did not
happen; :func:`never` is the bounded negative: it fails as soon as the condition
holds within the window. The short poll interval is the condition's check, not a
wait for anything. Where a callback can say so, wait on its event instead
(``threading.Event.wait``, ``queue.Queue.get(timeout=...)``, :func:`wait_matching`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import zenoh

from qdd_appliance.link.session import matching

WAIT_S = 10.0
POLL_S = 0.01

What = str | Callable[[], str]


def _text(what: What) -> str:
    return what if isinstance(what, str) else what()


def holds_within(cond: Callable[[], object], timeout: float) -> bool:
    """True as soon as ``cond()`` is true; False if it is not within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not cond():
        rest = deadline - time.monotonic()
        if rest <= 0:
            return False
        time.sleep(min(POLL_S, rest))
    return True


def wait_for(cond: Callable[[], object], timeout: float = WAIT_S,
             what: What = "the condition") -> None:
    """Until ``cond()`` is true; fails after ``timeout`` s naming ``what`` (a text, or a
    function that makes one when it is needed: the state to show)."""
    if not holds_within(cond, timeout):
        raise AssertionError(f"timed out after {timeout:g} s waiting for {_text(what)}")


def never(cond: Callable[[], object], within: float, what: What) -> None:
    """That ``cond()`` stays false for ``within`` s (ends with a failure naming ``what``
    as soon as it turns true)."""
    if holds_within(cond, within):
        raise AssertionError(f"{_text(what)} (within {within:g} s)")


def wait_matching(pub: zenoh.Publisher, timeout: float = WAIT_S,
                  what: str = "a matching subscriber") -> None:
    """Until zenoh reports a subscriber matching ``pub`` (its matching listener's
    event; the status is checked once the listener is declared)."""
    matched = threading.Event()
    listener = pub.declare_matching_listener(
        lambda status: matched.set() if status.matching else None)
    try:
        if not (matching(pub) or matched.wait(timeout)):
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what} "
                                 f"on {pub.key_expr}")
    finally:
        listener.undeclare()


def wait_visible(session: zenoh.Session, key: str, timeout: float = WAIT_S,
                 what: str = "the subscriber") -> None:
    """Until ``session`` knows of a subscriber on ``key`` (a probe publisher's matching)."""
    probe = session.declare_publisher(key)
    try:
        wait_matching(probe, timeout, what)
    finally:
        probe.undeclare()  # type: ignore[no-untyped-call]
