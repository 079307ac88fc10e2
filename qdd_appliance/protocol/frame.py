"""A CAN frame as plain, immutable data (no python-can types in the codec)."""

from __future__ import annotations

from typing import NamedTuple


class CanFrame(NamedTuple):
    """One frame (a named tuple: the control loop builds two every tick)."""

    arbitration_id: int
    data: bytes
    is_extended: bool

    def __str__(self) -> str:
        width = 8 if self.is_extended else 3
        return f"{self.arbitration_id:0{width}X} [{len(self.data)}] {self.data.hex(' ').upper()}"
