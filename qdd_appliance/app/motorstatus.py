"""Read one status from the motor, disturbing a running appliance as little as possible.

First it only listens: a periodic-status firmware, or an appliance already
commanding the motor, puts status frames on the bus unasked. Only if none comes
does it send zero current (the safe command), which a query-reply firmware
answers with a status.
"""

from __future__ import annotations

import time

from ..config.app import AppConfig
from ..errors import StatusTimeout
from ..hardware.driver import AkMotor
from ..protocol import MotorStatus
from ..protocol.profiles import FirmwareProfile
from .configured import configured_motor

LISTEN_S = 0.2
ATTEMPTS = 3
REPLY_WAIT_S = 0.2


def read_status(motor: AkMotor, *, listen_s: float = LISTEN_S, attempts: int = ATTEMPTS,
                reply_wait_s: float = REPLY_WAIT_S) -> tuple[MotorStatus, bool]:
    """The motor's status, and whether zero current had to be sent to get it."""
    status = _wait(motor, listen_s)
    if status is not None:
        return status, False
    for _ in range(attempts):
        motor.zero()
        status = _wait(motor, reply_wait_s)
        if status is not None:
            return status, True
    raise StatusTimeout(
        f"motor {motor.motor_id} (reply id {motor.reply_id:#x}, profile {motor.profile.name}) "
        f"did not answer: nothing in {listen_s:g} s of listening, nor after {attempts} "
        f"zero-current commands ({motor.counters.foreign} other frames seen)")


def status_from_config(cfg: AppConfig, profile: FirmwareProfile) -> tuple[MotorStatus, bool]:
    """Open the configured bus and read one status. With ``sim.enabled`` a virtual plant
    runs in this process, in real time, for as long as the read takes."""
    with configured_motor(cfg, profile, clock=time.monotonic) as on:
        return read_status(on.motor)


def _wait(motor: AkMotor, timeout_s: float) -> MotorStatus | None:
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        status = motor.poll(timeout=left)
        if status is not None:
            return status
    return None


__all__ = ["read_status", "status_from_config"]
