"""A bus that keeps a copy of every frame it carries, for logs and dumps.

:class:`TappedBus` wraps the bus the motor is driven on. Each frame sent or received is
put, stamped with the run's clock (simulated time in lockstep) and marked Tx or Rx, on a
queue; :meth:`TappedBus.drain` hands them to python-can listeners (a ``can.Logger``, a
frame printer) on whichever thread calls it, never the control loop's. So a CAN log lines
up with the recording's ``state.csv``, the appliance's own commands are logged as Tx,
and the same works on any bus (the plant's inter-process bus included), where a second
bus on the same channel would see nothing.
"""

from __future__ import annotations

import copy
import queue
from collections.abc import Callable, Sequence

import can

from ..protocol.frame import CanFrame
from .bus import FrameBus, from_message, to_message


class TappedBus(can.BusABC):
    def __init__(self, inner: can.BusABC, clock: Callable[[], float]) -> None:
        self.inner = inner
        self._clock = clock
        self._frames: queue.SimpleQueue[tuple[can.Message | CanFrame, bool, float]] = (
            queue.SimpleQueue())
        self._inner_frames: FrameBus | None = inner if isinstance(inner, FrameBus) else None
        self.channel_info = f"tap on {inner.channel_info}"
        super().__init__(channel="tap")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self._frames.put((msg, False, self._clock()))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout)
        if msg is not None:
            self._frames.put((msg, True, self._clock()))
        return msg, True

    def recv_frame_nowait(self) -> tuple[CanFrame, float] | None:
        """As :class:`~qdd_appliance.bus.FrameBus` (the driver's path every tick): the
        frame is queued as it is; :meth:`drain` makes the message, off the loop."""
        fb = self._inner_frames
        if fb is None:
            while True:  # error and remote frames are logged, and skipped
                msg = self.inner.recv(0.0)
                if msg is None:
                    return None
                if not (msg.is_error_frame or msg.is_remote_frame):
                    break
                self._frames.put((msg, True, self._clock()))
            frame = from_message(msg)
            self._frames.put((frame, True, self._clock()))
            return frame, float(msg.timestamp)
        got = fb.recv_frame_nowait()
        if got is not None:
            self._frames.put((got[0], True, self._clock()))
        return got

    def send_frame_nowait(self, frame: CanFrame) -> None:
        fb = self._inner_frames
        if fb is None:
            self.inner.send(to_message(frame), 0.01)
        else:
            fb.send_frame_nowait(frame)
        self._frames.put((frame, False, self._clock()))

    def shutdown(self) -> None:
        """This tap only; the bus it wraps belongs to whoever opened it."""
        super().shutdown()

    def drain(self, listeners: Sequence[can.Listener]) -> int:
        """Hand every frame so far to ``listeners``; how many there were."""
        n = 0
        while True:
            try:
                msg, rx, t = self._frames.get_nowait()
            except queue.Empty:
                return n
            logged = to_message(msg) if isinstance(msg, CanFrame) else copy.copy(msg)
            logged.is_rx, logged.timestamp = rx, t
            for listener in listeners:
                listener.on_message_received(logged)
            n += 1


__all__ = ["TappedBus"]
