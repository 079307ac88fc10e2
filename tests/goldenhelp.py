"""The golden-byte tests' shared pieces: the motor id, the firmware profiles, hex input.

Reference: /work/shared/reference/cubemars-ak-protocol.md. Every expected byte string below
was written down by hand from the notes (the arithmetic is in the comments), not produced
by the codec under test.
"""

from __future__ import annotations

from qdd_appliance.protocol.profiles import load_profile

MOTOR = 0x68  # AKA60-6 V3.2 default controller id (104)

SERVO = load_profile("ak60-6-servo")
MIT_V1 = load_profile("ak60-6-mit-v1")
MIT_V3 = load_profile("ak60-6-mit-v3")
SERVO_PROFILES = [load_profile("ak60-6-servo"), load_profile("ak60-6-servo-periodic"),
                  load_profile("ak80-9-servo")]


def h(text: str) -> bytes:
    return bytes.fromhex(text)
