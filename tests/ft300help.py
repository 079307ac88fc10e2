"""The FT 300 tests' shared pieces: the documented start command's bytes and one stream frame."""

from __future__ import annotations

from qdd_appliance.hardware.ft300 import encode_stream_frame

START_BYTES = bytes([0x09, 0x10, 0x01, 0x9A, 0x00, 0x01, 0x02, 0x02, 0x00, 0xCD, 0xCA])


def frame(fz: float, fx: float = 0.0) -> bytes:
    return encode_stream_frame(fx, 0.0, fz, 0.0, 0.0, 0.0)
