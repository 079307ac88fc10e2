"""The motor's status, decoded to output-shaft SI units."""

from __future__ import annotations

from typing import NamedTuple


class MotorStatus(NamedTuple):
    """One status reply. Position and velocity are at the output shaft. (A named tuple:
    the loop decodes one every tick.)"""

    motor_id: int
    position_rad: float
    velocity_rad_s: float
    current_a: float  # q-axis current as the firmware reports it
    temperature_c: float
    error_code: int
