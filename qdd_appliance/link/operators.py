"""Who is at the far end: :class:`OperatorWatch`, the link-loss decision's input.

An operator ``<name>`` is *present* while its liveliness token
``qdd/operator/<name>/presence`` exists **and** a valid HEARTBEAT that names it in
its zenoh attachment has arrived since the token appeared; a token alone is not an
operator. It is *heard* while its last such heartbeat is younger than the timeout,
measured from the frame's arrival in zenoh's callback. The link is ok while at least
one present operator is heard; until one has been present for the first time it
counts as ok, unless ``require_operator`` is set.

Thread use: zenoh's presence callback queues changes (:meth:`on_presence`, bounded);
the service thread records heartbeats (:meth:`heard`); the watch thread applies
the changes and decides (:meth:`assess`). Tokens and heartbeats share one lock.
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading

import zenoh

from ..errors import QddError
from ..queues import drain
from .keys import operator_presence, validate_chunk

PRESENCE_CAPACITY = 4096
#: An operator name in a sample's attachment is one key chunk of at most this many bytes.
MAX_OPERATOR_NAME = 64


class OperatorWatch:
    """Tokens, heartbeats by operator name, and the verdict: ok, or lost and why."""

    def __init__(self, timeout_s: float, *, require_operator: bool) -> None:
        self.timeout_s = timeout_s
        self.require_operator = require_operator
        self.presence_dropped = 0
        self.anonymous_heartbeats = 0
        self.operators: tuple[str, ...] = ()
        self._q: queue.Queue[tuple[str, bool]] = queue.Queue(PRESENCE_CAPACITY)
        self._lock = threading.Lock()
        self._tokens: set[str] = set()
        self._heard_by: dict[str, float] = {}
        self._ever = False

    @property
    def tokens(self) -> int:
        return len(self._tokens)

    def on_presence(self, sample: zenoh.Sample) -> bool:
        """zenoh's thread: queue the change; False if the queue was full (dropped)."""
        try:
            self._q.put_nowait((str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))
        except queue.Full:
            self.presence_dropped += 1
            return False
        return True

    def heard(self, who: str, arrived: float) -> bool:
        """A valid heartbeat from ``who`` (one that names nobody backs no token)."""
        if not who:
            self.anonymous_heartbeats += 1
            return False
        with self._lock:
            if len(self._heard_by) < PRESENCE_CAPACITY or who in self._heard_by:
                self._heard_by[who] = max(self._heard_by.get(who, -math.inf), arrived)
        return True

    def assess(self, now: float) -> tuple[bool, str]:
        """Apply the queued presence changes; (link ok, why not)."""
        for key, appeared in drain(self._q):
            with self._lock:
                if appeared:
                    self._tokens.add(key)
                else:
                    self._tokens.discard(key)
                    self._heard_by.pop(token_name(key), None)  # back: it must beat anew
        with self._lock:
            heard = {key: self._heard_by[token_name(key)] for key in self._tokens
                     if token_name(key) in self._heard_by}
            if len(self._heard_by) > len(heard) + 64:  # names heard that hold no token
                for name in [n for n, t in self._heard_by.items()
                             if now - t > self.timeout_s
                             and operator_presence(n) not in self._tokens]:
                    del self._heard_by[name]
        self.operators = tuple(sorted(heard))
        if heard:
            self._ever = True
        last = max(heard.values(), default=-math.inf)
        if not self._ever:
            return not self.require_operator, "no operator has connected yet"
        if not heard:
            return False, "no operator present"
        if now - last > self.timeout_s:
            return False, f"no operator heartbeat for {now - last:.1f} s"
        return True, ""


def token_name(key: str) -> str:
    """The operator name in ``qdd/operator/<name>/presence``."""
    parts = key.split("/")
    return parts[2] if len(parts) == 4 else key


def operator_named(attachment: zenoh.ZBytes | None) -> str:
    """The operator a sample's attachment names ("" for none, or not a valid name)."""
    if attachment is None or len(attachment) > MAX_OPERATOR_NAME:
        return ""
    with contextlib.suppress(UnicodeDecodeError, QddError):
        return validate_chunk(attachment.to_bytes().decode("ascii"), key="attachment")
    return ""


__all__ = ["MAX_OPERATOR_NAME", "PRESENCE_CAPACITY", "OperatorWatch", "operator_named",
           "token_name"]
