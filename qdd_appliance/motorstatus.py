"""Read one status from the motor, disturbing a running appliance as little as possible.

First it only listens: a periodic-status firmware, or an appliance already
commanding the motor, puts status frames on the bus unasked. Only if none comes
does it send zero current (the safe command), which a query-reply firmware
answers with a status.
"""

from __future__ import annotations

import time

from .clock import Clock
from .config import AppConfig
from .configured import configured_motor
from .driver import AkMotor
from .errors import MotorError, StatusTimeout
from .profiles import FirmwareProfile
from .protocol import MotorStatus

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


def refuse_other_commander(motor: AkMotor, clock: Clock, *, listen_s: float,
                           period_s: float) -> None:
    """Listen (sending nothing) for ``listen_s``; raise if another sender commands this
    motor, as a running appliance does at its loop rate. Two commanders would fight."""
    before = motor.counters.commands_seen
    deadline = clock.now() + listen_s
    while clock.now() < deadline:
        motor.poll()
        clock.sleep_until(clock.now() + period_s)
    motor.poll()
    seen = motor.counters.commands_seen - before
    if seen:
        raise MotorError(f"another process commands motor {motor.motor_id} ({seen} command "
                         f"frames in {listen_s:g} s): stop it first (is qdd-appliance "
                         "running? systemctl stop qdd-appliance)")


def first_status(motor: AkMotor, clock: Clock, *, period_s: float,
                 timeout_s: float) -> MotorStatus:
    """Zero current every ``period_s`` (on the injected clock) until a status comes: the
    start of anything that drives the motor. A motor error code or silence raises."""
    deadline = clock.now() + timeout_s
    while clock.now() < deadline:
        motor.zero()
        clock.sleep_until(clock.now() + period_s)
        st = motor.poll()
        if st is not None:
            motor.check(timeout_s)  # raises on a motor error code
            return st
    raise StatusTimeout(f"no status from motor {motor.motor_id} in {timeout_s:g} s of "
                        "zero-current commands")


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


__all__ = ["first_status", "read_status", "refuse_other_commander", "status_from_config"]
