"""Queue helpers shared by the threads that hand work to one another."""

from __future__ import annotations

import queue
from collections.abc import Iterator
from typing import Protocol, TypeVar

T = TypeVar("T")
T_co = TypeVar("T_co", covariant=True)


class NowaitQueue(Protocol[T_co]):
    """``queue.Queue`` and ``queue.SimpleQueue`` alike."""

    def get_nowait(self) -> T_co: ...


def drain(q: NowaitQueue[T]) -> Iterator[T]:
    """Every item in ``q`` now, without blocking; items put while draining come too."""
    while True:
        try:
            yield q.get_nowait()
        except queue.Empty:
            return


__all__ = ["NowaitQueue", "drain"]
