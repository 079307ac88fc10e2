"""CAN fuzz at the appliance's level: a third node on the bus sending garbage.

A :class:`CanFuzzer` is another node on the row's virtual bus (python-can's ``virtual``
interface: the frames are real bus traffic, which the driver drains with the motor's
replies). Each tick it sends a burst of frames drawn from a seeded generator:

- the motor's own status id with random payloads of any length (0-8 bytes), and with
  bit flips of the last real status (plausible-looking lies);
- random extended and standard ids with random payloads;
- remote frames (which the driver skips without counting).

Frames that the motor would take as a command to itself are not sent: another
commander on the bus is a different fault (the boot refuses to start beside one), and
the plant's motor would obey it. :meth:`CanFuzzer.check` holds the driver's counters to
what was sent: every data frame is counted once, as a status, a malformed status or a
foreign frame.
"""

from __future__ import annotations

import contextlib
import random
from dataclasses import dataclass

import can

from .. import protocol
from ..errors import ProtocolError
from ..hardware.driver import AkMotor

#: the row's totals: frames sent over its run
FUZZ_FRAMES = 100_000
FUZZ_PER_TICK = 20


@dataclass(slots=True)
class FuzzCounts:
    data: int = 0  # data frames sent (each must be counted by the driver)
    remote: int = 0  # remote frames sent (skipped, not counted)


class CanFuzzer:
    def __init__(self, bus: can.BusABC, motor: AkMotor, *, seed: int = 1,
                 total: int = FUZZ_FRAMES, per_tick: int = FUZZ_PER_TICK) -> None:
        self.bus, self.motor = bus, motor
        self.rng = random.Random(seed)
        self.total, self.per_tick = total, per_tick
        self.sent = FuzzCounts()
        c = motor.counters
        self._base = c.status + c.malformed + c.foreign
        self._status_id = motor.reply_id
        self._extended = motor.profile.ids.extended
        self._commands = motor.command_ids

    @property
    def done(self) -> bool:
        return self.sent.data + self.sent.remote >= self.total

    def burst(self) -> None:
        """This tick's frames."""
        for _ in range(min(self.per_tick, self.total - self.sent.data - self.sent.remote)):
            self.bus.send(self._frame())

    def _frame(self) -> can.Message:
        r = self.rng
        kind = r.random()
        if kind < 0.02:
            self.sent.remote += 1
            return can.Message(arbitration_id=r.getrandbits(11), is_extended_id=False,
                               is_remote_frame=True, dlc=r.randrange(9))
        if kind < 0.30:  # our status id, any length, any bytes
            arb, ext, data = self._status_id, self._extended, r.randbytes(r.randrange(9))
        elif kind < 0.50:  # our status id, a real-looking status with bits flipped
            arb, ext, data = self._status_id, self._extended, self._mutated()
        else:
            ext = r.random() < 0.6
            while True:
                arb = r.getrandbits(29 if ext else 11)
                if not (ext == self._extended and arb in self._commands):
                    break
            data = r.randbytes(r.randrange(9))
        self.sent.data += 1
        return can.Message(arbitration_id=arb, is_extended_id=ext, data=data)

    def _mutated(self) -> bytes:
        last = bytes(8)
        st = self.motor.last_status
        if st is not None:
            with contextlib.suppress(ProtocolError):
                last = protocol.encode_reply(self.motor.profile, st).data
        b = bytearray(last.ljust(8, b"\0")[:8])
        for _ in range(1 + self.rng.randrange(3)):
            bit = self.rng.randrange(64)
            b[bit // 8] ^= 1 << (bit % 8)
        return bytes(b)

    def uncounted(self, plant_sent: int) -> int:
        """Data frames the driver has not counted yet: the fuzz's so far and the plant's
        ``plant_sent`` replies since the fuzz began, less what the driver counted."""
        c = self.motor.counters
        return self.sent.data + plant_sent - (c.status + c.malformed + c.foreign - self._base)


__all__ = ["FUZZ_FRAMES", "FUZZ_PER_TICK", "CanFuzzer", "FuzzCounts"]
