"""The tick's bound codec (protocol/bound.py) against the generic codec, and the plant's
inter-process bus carrying frames without python-can Messages (plant/ipcbus.py)."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance import protocol
from qdd_appliance.errors import DecodeError, EncodeError
from qdd_appliance.hardware.bus import FrameBus
from qdd_appliance.plant.ipcbus import IpcBus, socket_pair
from qdd_appliance.protocol import CanFrame
from qdd_appliance.protocol.bound import BoundCodec
from qdd_appliance.protocol.profiles import available_profiles, load_profile

PROFILES = [load_profile(n) for n in available_profiles()]
MOTOR_ID = 0x68


def _outcome(call: object, *args: object) -> object:
    try:
        return call(*args)  # type: ignore[operator]
    except (EncodeError, DecodeError) as exc:
        return (type(exc), str(exc))


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
@settings(max_examples=300, deadline=None)
@given(amps=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.floats(min_value=-60, max_value=60), st.integers(-100, 100)))
def test_the_bound_current_command_is_the_generic_one(profile: protocol.FirmwareProfile,
                                                      amps: float) -> None:
    bound = BoundCodec(profile, MOTOR_ID)
    got = _outcome(bound.current, amps)
    want = _outcome(protocol.make_current_command, profile, MOTOR_ID, amps)
    if isinstance(want, tuple) and not isinstance(want, CanFrame):
        assert isinstance(got, tuple) and not isinstance(got, CanFrame)
        assert got[0] is want[0]  # refused alike (the messages may word it differently)
    else:
        assert got == want


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
@settings(max_examples=400, deadline=None)
@given(data=st.binary(min_size=0, max_size=10), extended=st.booleans(),
       low=st.integers(0, 0xFF), which=st.sampled_from(["reply", "other", "huge"]))
def test_the_bound_status_decoder_is_the_generic_one(profile: protocol.FirmwareProfile,
                                                     data: bytes, extended: bool, low: int,
                                                     which: str) -> None:
    base = profile.ids.reply_id(MOTOR_ID)
    arb = {"reply": base, "other": (base & ~0xFF) | low, "huge": 0x2000_0000 + low}[which]
    frame = CanFrame(arb, data, extended)
    got = _outcome(BoundCodec(profile, MOTOR_ID).status, frame)
    want = _outcome(protocol.decode_reply, profile, frame)
    assert _nan_same(got) == _nan_same(want)


def _nan_same(value: object) -> object:
    """NaN fields made comparable (a MIT V1 reply without a temperature byte)."""
    if isinstance(value, tuple):
        return tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in value)
    return value


def test_an_ipc_bus_carries_frames_without_messages_both_ways() -> None:
    a_sock, b_sock = socket_pair()
    a, b = IpcBus(a_sock, channel="a"), IpcBus(b_sock, channel="b")
    try:
        assert isinstance(a, FrameBus)
        frames = [CanFrame(0x2968, bytes([1, 2, 3, 4]), True), CanFrame(0x68, b"", False),
                  CanFrame(0x1FFF_FFFF, bytes(range(8)), True)]
        for f in frames:
            a.send_frame_nowait(f)
        b.send(can.Message(arbitration_id=0x11, is_error_frame=True, data=b""))  # skipped
        b.send(can.Message(arbitration_id=0x12, is_remote_frame=True, dlc=2))  # skipped
        b.send(can.Message(arbitration_id=0x13, data=b"\x07", is_extended_id=False))
        got = [b.recv(0.0) for _ in frames]
        assert [(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in got if m] == [
            tuple(f) for f in frames]
        frame, t = a.recv_frame_nowait() or (None, math.nan)
        assert frame == CanFrame(0x13, b"\x07", False) and t > 0
        assert a.recv_frame_nowait() is None  # nothing waits: never blocks
        with pytest.raises(can.CanOperationError, match="classic CAN"):
            a.send_frame_nowait(CanFrame(0x800, b"", False))  # an 11-bit id past 0x7FF
        b.shutdown()
        with pytest.raises(can.CanOperationError, match="closed"):
            a.recv_frame_nowait()
        assert a.peer_closed
    finally:
        a.shutdown()
        b.shutdown()
