"""An AK-series motor on an injected python-can bus.

Commands are built by the pure codec and sent here; status frames are matched on
the full arbitration id (never a command echo) and decoded; the age of the last
status is tracked against an injected clock. python-can errors become
:class:`~qdd_appliance.errors.BusError`. :func:`refuse_other_commander` and
:func:`first_status` start anything that drives the motor outside the appliance
(the calibrations).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import can

from .. import protocol
from ..clock import Clock
from ..errors import (
    BusError,
    DecodeError,
    EncodeError,
    MotorError,
    MotorFault,
    QddError,
    StatusTimeout,
)
from ..protocol import CanFrame, MotorStatus
from ..protocol.bound import BoundCodec
from ..protocol.profiles import FirmwareProfile
from .bus import FrameBus, recv_frame, send_frame


class CommandRangeError(EncodeError):
    """A command outside the motor's limits (the driver sent zero current instead)."""

    code = "command-range"


@dataclass(slots=True)
class DriverCounters:
    sent: int = 0
    status: int = 0
    malformed: int = 0  # frames on our reply id that did not decode
    foreign: int = 0  # frames for other ids (other motors, command echoes)
    commands_seen: int = 0  # of those, commands to this motor: another sender (own are not
    #                         received back), or a bus opened with receive_own_messages


class AkMotor:
    """One motor. Not thread-safe: one owner (the control loop) drives it."""

    def __init__(
        self,
        bus: can.BusABC,
        profile: FirmwareProfile,
        motor_id: int,
        *,
        clock: Callable[[], float],
    ) -> None:
        self.bus = bus
        self.profile = profile
        self.motor_id = motor_id
        self._clock = clock
        self.reply_id = profile.ids.reply_id(motor_id)
        self._command_ids = self._own_command_ids()
        self._extended = profile.ids.extended
        self._payload_id = profile.ids.reply_payload_motor_id
        self.last_status: MotorStatus | None = None
        self.last_status_time: float | None = None
        self.last_command: CanFrame | None = None
        self.last_command_current_a: float | None = None
        self.counters = DriverCounters()
        self._codec = BoundCodec(profile, motor_id)  # the tick's two codec calls
        # the tick's two bus calls without python-can Messages, where the bus has them
        self._frames: FrameBus | None = bus if isinstance(bus, FrameBus) else None
        self._limit_a = profile.current_limit_a
        self._query_reply = profile.status.mode == "query-reply"

    @property
    def command_ids(self) -> frozenset[int]:
        """The arbitration ids of commands to this motor."""
        return self._command_ids

    def _own_command_ids(self) -> frozenset[int]:
        base = self.profile.ids.command_base
        if self.profile.family == "servo":
            return frozenset(base | (t << 8) | self.motor_id for t in range(7))
        return frozenset({base | self.motor_id})

    # --- sending ----------------------------------------------------------------------

    def send(self, frame: CanFrame) -> None:
        fb = self._frames
        if fb is None:
            send_frame(self.bus, frame)
        else:
            try:
                fb.send_frame_nowait(frame)
            except (can.CanError, OSError, ValueError) as exc:
                raise BusError(f"send {frame} failed: {exc}") from exc
        self.last_command = frame
        self.counters.sent += 1

    def command_current(self, amps: float) -> None:
        """Command a q-axis current. Out-of-range or non-finite: zero is sent, then raise."""
        limit = self._limit_a
        if isinstance(amps, bool) or not isinstance(amps, int | float) or not math.isfinite(amps):
            self.zero()
            raise EncodeError(f"current command must be a finite number, got {amps!r}; "
                              f"zero current sent")
        if abs(amps) > limit:
            self.zero()
            raise CommandRangeError(f"current command {amps:.3f} A exceeds the profile limit "
                                    f"+/-{limit:g} A ({self.profile.name}); zero current sent")
        self.send(self._codec.current(float(amps)))
        self.last_command_current_a = float(amps)

    def zero(self) -> None:
        """The safe command: zero current. Raises BusError if the bus is gone."""
        self.send(protocol.make_zero_current(self.profile, self.motor_id))
        self.last_command_current_a = 0.0

    # --- receiving --------------------------------------------------------------------

    def _matches(self, frame: CanFrame) -> bool:
        if frame.is_extended != self._extended or frame.arbitration_id != self.reply_id:
            return False
        if frame.arbitration_id in self._command_ids:
            return False  # an echo of a command can never be a status
        if self._payload_id:
            return bool(frame.data) and frame.data[0] == self.motor_id
        return True

    def handle(self, frame: CanFrame, timestamp: float) -> MotorStatus | None:
        """Feed one received frame; returns the status if it was ours."""
        if not self._matches(frame):
            self.counters.foreign += 1
            if (frame.is_extended == self.profile.ids.extended
                    and frame.arbitration_id in self._command_ids):
                self.counters.commands_seen += 1
            return None
        try:
            status = self._codec.status(frame)
        except DecodeError:
            self.counters.malformed += 1
            return None
        self.last_status = status
        self.last_status_time = self._clock()
        self.counters.status += 1
        return status

    def poll(self, timeout: float = 0.0, *, max_frames: int = 64) -> MotorStatus | None:
        """Drain received frames (wait up to ``timeout`` for the first); the newest status."""
        newest: MotorStatus | None = None
        fb = self._frames
        if fb is not None and timeout == 0.0:  # the control loop's drain, every tick
            for _ in range(max_frames):
                try:
                    got = fb.recv_frame_nowait()
                except (can.CanError, OSError, ValueError) as exc:
                    raise BusError(f"receive failed: {exc}") from exc
                if got is None:
                    break
                status = self.handle(*got)
                if status is not None:
                    newest = status
            return newest
        wait: float | None = timeout
        for _ in range(max_frames):
            got = recv_frame(self.bus, wait)
            if got is None:
                break
            status = self.handle(*got)
            if status is not None:
                newest = status
            wait = 0.0
        return newest

    def status_surplus(self) -> int:
        """How many more statuses than commands this motor has answered with, in
        query-reply mode (0 otherwise): a motor answers each command once at most, so a
        surplus is another node answering on its id (or frames replayed onto the bus)."""
        if not self._query_reply:
            return 0
        return max(0, self.counters.status - self.counters.sent)

    def status_age(self) -> float:
        """Seconds since the last status (inf if none yet)."""
        if self.last_status_time is None:
            return math.inf
        return self._clock() - self.last_status_time

    def check(self, max_age_s: float) -> MotorStatus:
        """The last status, raising if it is too old or reports a fault."""
        if self.last_status is None or self.status_age() > max_age_s:
            raise StatusTimeout(f"no status from motor {self.motor_id} for "
                                f"{self.status_age():.3f} s (limit {max_age_s:.3f} s)")
        code = self.last_status.error_code
        if code:
            raise MotorFault(code, self.profile.error_name(code))
        return self.last_status

    def safe_zero(self) -> bool:
        """Best effort zero current for exit paths; True if it reached the bus."""
        try:
            self.zero()
        except QddError:
            return False
        return True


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


__all__ = ["AkMotor", "BusError", "CommandRangeError", "DriverCounters", "first_status",
           "refuse_other_commander"]
