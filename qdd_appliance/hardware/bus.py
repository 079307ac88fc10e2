"""Opening a python-can bus from configuration, with errors in the project's terms."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import can

from ..errors import BusError
from ..protocol.frame import CanFrame
from .virtualbus import FrameVirtualBus

#: Interfaces we accept. udp_multicast is refused: its traffic leaves loopback.
ALLOWED_INTERFACES = ("socketcan", "virtual", "pcan", "slcan", "kvaser", "gs_usb", "seeedstudio")


@dataclass(frozen=True, slots=True)
class BusConfig:
    interface: str = "virtual"
    channel: str = "qdd"
    bitrate: int = 1_000_000


def open_bus(cfg: BusConfig, *, receive_own_messages: bool = False) -> can.BusABC:
    """Open the bus ``cfg`` names (``socketcan``/``can0`` on the Pi, ``virtual`` here)."""
    if cfg.interface not in ALLOWED_INTERFACES:
        raise BusError(
            f"bus.interface {cfg.interface!r} is not supported "
            f"(use one of {', '.join(ALLOWED_INTERFACES)})"
        )
    kwargs: dict[str, Any] = {"receive_own_messages": receive_own_messages}
    if cfg.interface != "socketcan":  # socketcan takes the bitrate from `ip link`
        kwargs["bitrate"] = cfg.bitrate
    try:
        if cfg.interface == "virtual":  # the same bus, carrying frames without Messages
            return FrameVirtualBus(channel=cfg.channel, **kwargs)
        return can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusError(f"cannot open {cfg.interface} bus {cfg.channel!r}: {exc}") from exc


@runtime_checkable
class FrameBus(Protocol):
    """A bus that carries the codec's frames itself, without python-can's Message (the
    plant's inter-process bus, and a tap over it). The driver uses these two calls, when
    its bus has them, for the control loop's receive and send of every tick; they raise
    python-can's errors, as ``recv`` and ``send`` do."""

    def recv_frame_nowait(self) -> tuple[CanFrame, float] | None: ...

    def send_frame_nowait(self, frame: CanFrame) -> None: ...


def to_message(frame: CanFrame) -> can.Message:
    return can.Message(
        arbitration_id=frame.arbitration_id,
        data=frame.data,
        is_extended_id=frame.is_extended,
    )


def from_message(msg: can.Message) -> CanFrame:
    return CanFrame(int(msg.arbitration_id), bytes(msg.data), bool(msg.is_extended_id))


def send_frame(bus: can.BusABC, frame: CanFrame, timeout: float | None = 0.01) -> None:
    try:
        bus.send(to_message(frame), timeout=timeout)
    except (can.CanError, OSError, ValueError) as exc:
        raise BusError(f"send {frame} failed: {exc}") from exc


def recv_frame_nowait(bus: can.BusABC, frames: FrameBus | None) -> tuple[CanFrame, float] | None:
    """:func:`recv_frame` with no wait, through ``frames`` (``bus`` as a FrameBus) if given."""
    if frames is None:
        return recv_frame(bus, 0.0)
    try:
        return frames.recv_frame_nowait()
    except (can.CanError, OSError, ValueError) as exc:
        raise BusError(f"receive failed: {exc}") from exc


def send_frame_nowait(bus: can.BusABC, frames: FrameBus | None, frame: CanFrame) -> None:
    """:func:`send_frame`, through ``frames`` (``bus`` as a FrameBus) if given."""
    if frames is None:
        send_frame(bus, frame)
        return
    try:
        frames.send_frame_nowait(frame)
    except (can.CanError, OSError, ValueError) as exc:
        raise BusError(f"send {frame} failed: {exc}") from exc


def recv_frame(bus: can.BusABC, timeout: float | None) -> tuple[CanFrame, float] | None:
    """One data frame and its receive timestamp, or None on timeout. Error and remote
    frames are skipped, and the next frame read at once: a remote frame on the bus must
    not end a drain early and leave the motor's reply for the next tick."""
    while True:
        try:
            msg = bus.recv(timeout=timeout)
        except (can.CanError, OSError, ValueError) as exc:
            raise BusError(f"receive failed: {exc}") from exc
        if msg is None:
            return None
        if not (msg.is_error_frame or msg.is_remote_frame):
            return from_message(msg), float(msg.timestamp)
        timeout = 0.0
