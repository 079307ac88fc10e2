"""Zero current from a separate process: what systemd's ExecStopPost runs.

The appliance ends every run at zero current itself; this is the backstop for
when it could not (a crash, a watchdog kill). The motor is backdrivable, so zero
current is the safe state. It opens the bus from configuration, sends the
profile's zero-current command a few times, and reports how many frames went out.

Frames sent are not a motor stopped: :func:`safe_stop_confirmed` then listens for
the motor's own status and calls the stop *confirmed* only when one arrives after
the zero frames with the current within ``ZERO_TOLERANCE_A`` of zero. A
periodic-status firmware sends it unasked; a query-reply one answers each command,
so while no such status has come it re-sends zero current (the safe command, which
is also the query) every ``interval_s`` until ``confirm_s`` has passed. No status
at all (an empty bus, a motor without power) or a current that stays up is *not
confirmed*, with the reason.

Light on purpose (systemd runs it right after a crash): the bus, the protocol and
the driver's frame matching, nothing of the appliance.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import BusError
from ..protocol import MotorStatus
from ..protocol.profiles import FirmwareProfile
from .bus import BusConfig, open_bus
from .driver import AkMotor

FRAMES = 3
INTERVAL_S = 0.010
#: After the zero frames, how long to wait for the motor's status at zero current.
CONFIRM_S = 0.5
#: A status current within this of zero confirms the stop (measurement noise and the
#: profile's quantisation; the boot self-test refuses 0.5 A while commanded zero).
ZERO_TOLERANCE_A = 0.25


@dataclass(frozen=True, slots=True)
class SafeStopResult:
    """How a safe stop went: the zero frames sent, and whether the motor confirmed zero
    current (``status``: the status that did, or the last one seen)."""

    sent: int
    confirmed: bool
    status: MotorStatus | None
    why: str = ""  # when not confirmed
    queries: int = 0  # zero frames re-sent while waiting for a status


def safe_stop(bus_cfg: BusConfig, profile: FirmwareProfile, motor_id: int, *,
              frames: int = FRAMES, interval_s: float = INTERVAL_S,
              sleep: Callable[[float], None] = time.sleep) -> int:
    """Send ``frames`` zero-current commands ``interval_s`` apart; the number sent.

    Raises BusError if the bus cannot be opened, or if not one frame could be sent.
    """
    return safe_stop_confirmed(bus_cfg, profile, motor_id, frames=frames,
                               interval_s=interval_s, confirm_s=0.0, sleep=sleep).sent


def safe_stop_confirmed(bus_cfg: BusConfig, profile: FirmwareProfile, motor_id: int, *,
                        frames: int = FRAMES, interval_s: float = INTERVAL_S,
                        confirm_s: float = CONFIRM_S,
                        sleep: Callable[[float], None] = time.sleep,
                        clock: Callable[[], float] = time.monotonic) -> SafeStopResult:
    """Send ``frames`` zero-current commands ``interval_s`` apart, then wait up to
    ``confirm_s`` (0: not at all) for the motor's status at zero current (see the
    module). Raises BusError if the bus cannot be opened, or if not one frame could be
    sent."""
    bus = open_bus(bus_cfg)
    motor = AkMotor(bus, profile, motor_id, clock=clock)
    try:
        if confirm_s > 0:
            motor.poll(0.0)  # what came before the zero frames confirms nothing
        sent, last_error = _send_zeros(motor, frames, interval_s, sleep)
        if sent == 0:
            raise BusError(f"no zero-current frame reached the {bus_cfg.interface} bus "
                           f"{bus_cfg.channel!r}: {last_error}")
        if confirm_s <= 0:
            return SafeStopResult(sent, False, None, "not asked to confirm")
        return _confirm(motor, sent, confirm_s, interval_s, clock)
    finally:
        bus.shutdown()


def _send_zeros(motor: AkMotor, frames: int, interval_s: float,
                sleep: Callable[[float], None]) -> tuple[int, BusError | None]:
    sent = 0
    last_error: BusError | None = None
    for i in range(frames):
        if i:
            sleep(interval_s)
        try:
            motor.zero()
            sent += 1
        except BusError as exc:
            last_error = exc
    return sent, last_error


def _confirm(motor: AkMotor, sent: int, confirm_s: float, interval_s: float,
             clock: Callable[[], float]) -> SafeStopResult:
    """Listen for a status at zero current; re-send zero (the query) while none comes."""
    deadline = clock() + confirm_s
    last: MotorStatus | None = None
    queries = 0
    while (left := deadline - clock()) > 0:
        status = motor.poll(timeout=min(left, max(interval_s, 0.001)))
        if status is not None:
            last = status
            if abs(status.current_a) <= ZERO_TOLERANCE_A:
                return SafeStopResult(sent, True, status, queries=queries)
            continue
        try:
            motor.zero()  # a query-reply firmware answers each command
            queries += 1
        except BusError:
            pass  # the frames before went out; keep listening
    if last is None:
        why = (f"no status from motor {motor.motor_id} (reply id {motor.reply_id:#x}) within "
               f"{confirm_s:g} s of the zero frames ({motor.counters.foreign} other frames "
               "seen): is it powered and on this bus?")
    else:
        why = (f"motor {motor.motor_id} still reports {last.current_a:+.2f} A "
               f"{confirm_s:g} s after the zero frames")
    return SafeStopResult(sent, False, last, why, queries)


__all__ = ["CONFIRM_S", "FRAMES", "INTERVAL_S", "ZERO_TOLERANCE_A", "SafeStopResult",
           "safe_stop", "safe_stop_confirmed"]
