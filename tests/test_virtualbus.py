"""The virtual bus that carries frames without Messages (hardware/virtualbus.py): the
same channel as python-can's own virtual nodes, in order, both ways."""

from __future__ import annotations

import uuid

import can
import pytest

from qdd_appliance.hardware.bus import BusConfig, open_bus
from qdd_appliance.hardware.virtualbus import FrameVirtualBus
from qdd_appliance.protocol import CanFrame

A = CanFrame(0x168, b"\x01\x02", True)
B = CanFrame(0x2968, b"\x03\x04\x05", True)


def test_frames_and_messages_share_a_channel_with_plain_virtual_nodes() -> None:
    channel = f"vb-{uuid.uuid4().hex}"
    fast = open_bus(BusConfig("virtual", channel))
    other = open_bus(BusConfig("virtual", channel))
    plain = can.Bus(interface="virtual", channel=channel)
    try:
        assert isinstance(fast, FrameVirtualBus)
        assert isinstance(other, FrameVirtualBus)
        fast.send_frame_nowait(A)
        plain.send(can.Message(arbitration_id=0x7FF, is_remote_frame=True))  # skipped
        plain.send(can.Message(arbitration_id=B.arbitration_id, data=B.data,
                               is_extended_id=True))
        got = [other.recv_frame_nowait(), other.recv_frame_nowait(), other.recv_frame_nowait()]
        assert [g[0] if g else None for g in got] == [A, B, None]
        msg = plain.recv(timeout=0.0)  # the plain node gets a Message of the frame
        assert msg is not None
        assert (msg.arbitration_id, bytes(msg.data), msg.is_extended_id) == A
        assert plain.recv(timeout=0.0) is None
        assert fast.recv_frame_nowait() is not None  # the plain node's data frame
        other.send_frame_nowait(B)
        back = fast.recv(timeout=0.0)  # python-can's recv turns a queued frame into one
        assert back is not None and (back.arbitration_id, bytes(back.data)) == B[:2]
        assert fast.recv_frame_nowait() is None
    finally:
        for bus in (fast, other, plain):
            bus.shutdown()


def test_a_shut_bus_refuses_frames() -> None:
    bus = open_bus(BusConfig("virtual", f"vb-{uuid.uuid4().hex}"))
    bus.shutdown()
    assert isinstance(bus, FrameVirtualBus)
    with pytest.raises(can.CanOperationError):
        bus.send_frame_nowait(A)
    with pytest.raises(can.CanOperationError):
        bus.recv_frame_nowait()


def test_python_can_filters_still_apply_to_frames() -> None:
    channel = f"vb-{uuid.uuid4().hex}"
    rx, tx = open_bus(BusConfig("virtual", channel)), open_bus(BusConfig("virtual", channel))
    try:
        assert isinstance(rx, FrameVirtualBus) and isinstance(tx, FrameVirtualBus)
        rx.set_filters([{"can_id": B.arbitration_id, "can_mask": 0x1FFFFFFF,
                         "extended": True}])
        tx.send_frame_nowait(A)
        tx.send_frame_nowait(B)
        got = rx.recv_frame_nowait()
        assert got is not None and got[0] == B and rx.recv_frame_nowait() is None
    finally:
        rx.shutdown()
        tx.shutdown()
