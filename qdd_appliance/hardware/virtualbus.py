"""python-can's ``virtual`` bus with the codec's frames carried directly (a
:class:`~.bus.FrameBus`), for the lockstep rig, where the plant and the appliance trade
two frames every simulated millisecond.

python-can's :class:`~can.interfaces.virtual.VirtualBus` deep-copies a
:class:`can.Message` for each receiver and hands it over through a locked
:class:`queue.Queue`: about half of the appliance's driver time in lockstep, and a fifth
of a lockstep run's CPU. :class:`FrameVirtualBus` is the same bus on the same channels
(a plain ``virtual`` node on the channel still sends to it and receives from it), with:

- a :class:`queue.SimpleQueue` as its receive queue (C, no Python-level lock; it is
  unbounded, as the virtual bus's default ``rx_queue_size=0`` is);
- ``send_frame_nowait(frame)``: the frame itself, with its timestamp, onto the queue of
  each other :class:`FrameVirtualBus` on the channel (a :class:`CanFrame` is an immutable
  tuple: nothing to copy), and a :class:`can.Message` onto a plain node's;
- ``recv_frame_nowait()``: the next data frame, whichever of the two was queued (error
  and remote frames are skipped, as :func:`~.bus.recv_frame` skips them);
- ``recv`` and ``send`` as python-can's, a queued frame turned into a Message on receipt.

Delivery order, timestamps (``time.time()`` at send) and what each node receives are
the virtual bus's, so the lockstep runs are bit for bit the same.
"""

from __future__ import annotations

import queue
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus, channels_lock

from ..protocol.frame import CanFrame

_Queued = tuple[CanFrame, float]


class FrameVirtualBus(VirtualBus):
    """A ``virtual`` node that also carries frames without Messages (module doc)."""

    def __init__(self, channel: Any = "channel-0", receive_own_messages: bool = False,
                 **kwargs: Any) -> None:
        super().__init__(channel=channel, receive_own_messages=receive_own_messages,
                         **kwargs)
        fast: queue.SimpleQueue[can.Message | _Queued] = queue.SimpleQueue()
        with channels_lock:  # the same place in the channel's list, a faster queue
            nodes: list[Any] = self.channel
            nodes[nodes.index(self.queue)] = fast
            self.queue = fast  # type: ignore[assignment]
        self._rx = fast
        self._nodes = nodes

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_if_open()
        try:
            item = self._rx.get(block=True, timeout=timeout)
        except queue.Empty:
            return None, False
        return (item if isinstance(item, can.Message) else self._message(item)), False

    def _message(self, item: _Queued) -> can.Message:
        """A queued frame as the Message python-can's virtual bus would have delivered."""
        (arbitration_id, data, extended), stamp = item
        return can.Message(timestamp=stamp, arbitration_id=arbitration_id, data=data,
                           is_extended_id=extended, channel=self.channel_id, is_rx=True)

    def recv_frame_nowait(self) -> tuple[CanFrame, float] | None:
        """The next data frame waiting (that python-can's filters, if set, let through)
        and its timestamp, or None (never blocks)."""
        self._check_if_open()
        q, filtered = self._rx, bool(self._filters)
        while not q.empty():  # one consumer: the control loop (or the plant)
            item = q.get_nowait()
            if not isinstance(item, can.Message):
                if not filtered:
                    return item
                item = self._message(item)
            if (not (item.is_error_frame or item.is_remote_frame)
                    and (not filtered or self._matches_filters(item))):
                return _frame_of(item)
        return None

    def send_frame_nowait(self, frame: CanFrame) -> None:
        """Send ``frame`` to every other node on the channel (and to this one, with
        ``receive_own_messages``)."""
        self._check_if_open()
        stamp = time.time()
        own = self._rx
        for q in self._nodes:
            if q is own and not self.receive_own_messages:
                continue
            if type(q) is queue.SimpleQueue:  # a FrameVirtualBus's: the frame as it is
                q.put((frame, stamp))
            else:  # a plain virtual node's: the Message it expects
                q.put(self._message((frame, stamp)))


def _frame_of(msg: can.Message) -> _Queued:
    return (CanFrame(int(msg.arbitration_id), bytes(msg.data), bool(msg.is_extended_id)),
            float(msg.timestamp))


__all__ = ["FrameVirtualBus"]
