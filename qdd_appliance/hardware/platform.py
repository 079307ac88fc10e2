"""The tissue platform: an AK80-9 on a lead screw, position-commanded over the bus.

The motor's own position loop moves it: servo firmware in position mode (packet 4) or
position-velocity mode (packet 6, the profile's trapezoid), MIT firmware with a
position-impedance command. Travel is in mm from home, through the lead screw's pitch:
home is where it stands (:meth:`TissuePlatform.home`: the firmware's origin set there)
or, on servo firmware, a backoff from an end found by creeping onto its stop in speed
mode (:meth:`TissuePlatform.home_at_end`). Targets outside the soft
limits are refused (:class:`~qdd_appliance.errors.TravelLimitError`), never clamped.
A status older than the timeout, a motor error code or a bus error latches a fault:
the motor gets zero current and nothing moves until :meth:`TissuePlatform.reset`.
Every exit (``close``, the ``with`` block) sends zero current, faulted or not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import can

from .. import protocol
from ..clock import Clock
from ..errors import ConfigError, MotorError, PlatformFault, QddError, TravelLimitError
from ..protocol import CanFrame, MitCommand, MitSpecial, MotorStatus
from ..protocol.profiles import FirmwareProfile
from .driver import AkMotor, first_status

PlatformMode = Literal["position", "position-velocity"]
#: where home is: where the platform stands, or backed off from its low or high end
Homing = Literal["here", "low-end", "high-end"]
HOME_SETTLE_S = 0.3  # homing at an end: the speed loop's start, not yet a stall
HOME_STALL_S = 0.1  # below a fifth of the homing speed this long: on the stop
HOME_SETTLED_MM = 0.2  # home reached: this close (mm), and slower than this (mm/s)
HOME_SETTLE_MAX_S = 3.0
HOME_MEAN_TAU_S = 0.5  # the creep's running mean current, which a stop's push rises above


@dataclass(frozen=True, slots=True)
class PlatformSettings:
    lead_mm_per_rev: float = 32.0  # the screw's lift per output revolution
    min_mm: float = -15.0  # soft travel limits, from home
    max_mm: float = 25.0
    status_timeout_s: float = 0.1
    overtravel_mm: float = 3.0  # measured beyond a soft limit by this much: the fault latches
    mode: PlatformMode = "position"  # servo firmware only (MIT is always impedance)
    speed_mm_s: float = 200.0  # position-velocity mode's speed and acceleration limits
    accel_mm_s2: float = 4000.0
    # homing at an end (servo firmware): creep at this speed until the current rises this
    # far above the creep's own, or a stall, says it is on the stop; the origin set
    # there, back off to home
    homing: Homing = "here"
    home_speed_mm_s: float = 5.0
    home_stall_current_a: float = 1.0
    home_backoff_mm: float = 20.0
    home_max_travel_mm: float = 300.0
    mit_kp_nm_per_rad: float = 60.0  # MIT firmware's position stiffness and damping
    mit_kd_nm_s_per_rad: float = 1.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lead_mm_per_rev) and self.lead_mm_per_rev > 0):
            raise ConfigError(f"lead must be > 0 mm/rev, got {self.lead_mm_per_rev!r}",
                              key="lead_mm_per_rev")
        if not (math.isfinite(self.min_mm) and math.isfinite(self.max_mm)
                and self.min_mm < 0.0 < self.max_mm):
            raise ConfigError(f"travel limits must hold home: min_mm {self.min_mm!r} < 0 < "
                              f"max_mm {self.max_mm!r}", key="min_mm")
        if not (math.isfinite(self.overtravel_mm) and self.overtravel_mm > 0):
            raise ConfigError(f"overtravel must be > 0 mm, got {self.overtravel_mm!r}",
                              key="overtravel_mm")
        if self.homing not in get_args(Homing):
            raise ConfigError(f"homing must be one of {list(get_args(Homing))}, got "
                              f"{self.homing!r}", key="homing")
        if self.mode not in get_args(PlatformMode):
            raise ConfigError(f"mode must be one of {list(get_args(PlatformMode))}, got "
                              f"{self.mode!r}", key="mode")
        if not self.status_timeout_s > 0:
            raise ConfigError(f"status timeout must be > 0 s, got {self.status_timeout_s!r}",
                              key="status_timeout_s")


def encoder_range_rad(profile: FirmwareProfile) -> float:
    """How far from the origin (output rad) the profile's status frame reports a position."""
    if profile.mit is not None and profile.family == "mit-v1":
        return min(-profile.mit.p_min, profile.mit.p_max)
    return math.radians(32767 * profile.status.position_deg_per_lsb)


def check_reach(profile: FirmwareProfile, settings: PlatformSettings) -> None:
    """ConfigError (at max_mm) if the travel limits pass what the status can report."""
    reach = max(-settings.min_mm, settings.max_mm) * 2.0 * math.pi / settings.lead_mm_per_rev
    top = encoder_range_rad(profile)
    if reach >= top:
        raise ConfigError(f"travel limits [{settings.min_mm:g}, {settings.max_mm:g}] mm at "
                          f"{settings.lead_mm_per_rev:g} mm/rev pass the range the "
                          f"{profile.name} status reports (+/-{top:.1f} rad from home)",
                          key="max_mm")


def bus_ids(profile: FirmwareProfile, motor_id: int) -> frozenset[tuple[bool, int]]:
    """Every (extended, arbitration id) a motor uses: its commands and its status."""
    ids = profile.ids
    if profile.family == "servo":
        cmds = {ids.command_base | (t << 8) | motor_id for t in range(7)}
    else:
        cmds = {ids.command_base | motor_id}
    out = {(ids.extended, c) for c in cmds}
    if not ids.reply_payload_motor_id:  # a shared reply id is told apart by its payload
        out.add((ids.extended, ids.reply_id(motor_id)))
    return frozenset(out)


def ids_clash(a: FirmwareProfile, a_id: int, b: FirmwareProfile, b_id: int) -> bool:
    """Would these two motors share a command or status id on one bus?"""
    if a.ids.reply_payload_motor_id and b.ids.reply_payload_motor_id and a_id == b_id:
        return True
    return bool(bus_ids(a, a_id) & bus_ids(b, b_id))


class TissuePlatform:
    """One platform motor on an injected bus and clock. One owner drives it."""

    def __init__(self, bus: can.BusABC, profile: FirmwareProfile, motor_id: int,
                 settings: PlatformSettings, clock: Clock) -> None:
        if profile.family == "servo" and profile.servo is None:
            raise ConfigError(f"profile {profile.name} has no servo scales", key="profile")
        self.motor = AkMotor(bus, profile, motor_id, clock=clock.now)
        self.profile = profile
        self.settings = settings
        self.clock = clock
        self.home_rad: float | None = None
        self.target_mm: float | None = None
        self.fault: str | None = None
        self._rad_per_mm = 2.0 * math.pi / settings.lead_mm_per_rev
        check_reach(profile, settings)

    # --- units ------------------------------------------------------------------------

    def position_mm(self, status: MotorStatus | None = None) -> float:
        """The platform's position from home (mm), from ``status`` or the last one."""
        st = status or self.motor.last_status
        if st is None or self.home_rad is None:
            raise MotorError("platform position unknown: not homed")
        return (st.position_rad - self.home_rad) / self._rad_per_mm

    def check_target(self, mm: float) -> float:
        """``mm`` if inside the soft limits, else TravelLimitError (never clamped)."""
        s = self.settings
        if isinstance(mm, bool) or not (isinstance(mm, int | float) and math.isfinite(mm)):
            raise TravelLimitError(f"platform target must be a finite number, got {mm!r}")
        if not s.min_mm <= mm <= s.max_mm:
            raise TravelLimitError(f"platform target {mm:.3f} mm is outside the soft limits "
                                   f"[{s.min_mm:g}, {s.max_mm:g}] mm")
        return float(mm)

    # --- starting and moving ----------------------------------------------------------

    def home(self, *, timeout_s: float = 2.0, period_s: float = 0.01) -> float:
        """Take the current position as home: the firmware's origin is set there (servo:
        set-origin, MIT: set-zero, after which the motor is silent for up to about 1.5 s),
        then zero current until a status answers. Returns the motor's angle at home (rad,
        about 0). Refused while a fault is latched."""
        self._refuse_if_faulted()
        p, mid = self.profile, self.motor.motor_id
        try:
            if p.family == "mit-v1":
                self.motor.send(protocol.make_special(p, mid, MitSpecial.ENTER))
                first_status(self.motor, self.clock, period_s=period_s, timeout_s=timeout_s)
                self.motor.send(protocol.make_special(p, mid, MitSpecial.SET_ZERO))
            else:
                self.motor.send(protocol.make_set_origin(p, mid, 0))
            self.motor.poll()  # set aside any status from before the origin moved
            st = first_status(self.motor, self.clock, period_s=period_s, timeout_s=timeout_s)
        except QddError as exc:
            self._latch(f"homing: {exc}")
            raise PlatformFault(self.fault or str(exc)) from exc
        self.home_rad = st.position_rad
        self.target_mm = 0.0
        return st.position_rad

    def home_configured(self) -> float:
        """Home as ``settings.homing`` says: here, or at the low or high end."""
        if self.settings.homing == "here":
            self.home()
            return 0.0
        return self.home_at_end(-1 if self.settings.homing == "low-end" else 1)

    def home_at_end(self, direction: int, *, period_s: float = 0.002) -> float:
        """Servo firmware: creep toward the end (``direction`` -1: low, +1: high) in speed
        mode until the current reaches ``home_stall_current_a`` or the motor stalls; zero
        current, the firmware's origin set there, then home is ``home_backoff_mm`` back
        from the end (moved there). A soft limit toward that end must lie inside the
        backoff. A status timeout, an error code or no end within ``home_max_travel_mm``
        latches the fault. Returns the end's position from the new home (mm)."""
        self._refuse_if_faulted()
        s, p, mid = self.settings, self.profile, self.motor.motor_id
        if p.family != "servo":
            raise ConfigError(f"{p.name}: homing at an end needs servo firmware (speed "
                              "mode); home where it stands instead", key="homing")
        if direction not in (-1, 1):
            raise ValueError(f"direction must be -1 or +1, got {direction!r}")
        limit = s.min_mm if direction < 0 else s.max_mm
        if abs(limit) >= s.home_backoff_mm:
            raise ConfigError(f"the soft limit toward that end ({limit:g} mm) must lie inside "
                              f"the homing backoff ({s.home_backoff_mm:g} mm)", key="min_mm"
                              if direction < 0 else "max_mm")
        self.home_rad = None
        start = self.home(period_s=0.01)  # a status, and an origin where it stands
        erpm = direction * p.motor.output_rad_s_to_erpm(s.home_speed_mm_s * self._rad_per_mm)
        self._creep_to_end(protocol.make_rpm(p, mid, erpm), start, direction, period_s)
        self.stop()
        self.home_rad = None
        end_rad = self.home(period_s=0.01)  # the firmware's origin on the end
        self.home_rad = end_rad - direction * s.home_backoff_mm * self._rad_per_mm
        self._back_off(direction, period_s)
        return direction * s.home_backoff_mm

    def _homing_status(self, frame: CanFrame, period_s: float) -> MotorStatus:
        """One homing period: the command, then the status (timeout and error checked)."""
        try:
            self.motor.send(frame)
            self.clock.sleep_until(self.clock.now() + period_s)
            self.motor.poll()
            return self.motor.check(self.settings.status_timeout_s)
        except QddError as exc:
            self._latch(f"homing: {exc}")
            raise PlatformFault(self.fault or str(exc)) from exc

    def _creep_to_end(self, frame: CanFrame, start_rad: float, direction: int,
                      period_s: float) -> None:
        """Until on the stop: the current risen ``home_stall_current_a`` above its running
        mean (the creep's own friction), at the rated current, or too slow too long."""
        s = self.settings
        slow_for, mean_a, t0 = 0.0, math.nan, self.clock.now()
        alpha = period_s / HOME_MEAN_TAU_S
        while True:
            st = self._homing_status(frame, period_s)
            moved_mm = direction * (st.position_rad - start_rad) / self._rad_per_mm
            if moved_mm > s.home_max_travel_mm:
                self._latch(f"homing: no end within {s.home_max_travel_mm:g} mm")
                raise PlatformFault(self.fault or "homing")
            if self.clock.now() - t0 < HOME_SETTLE_S:
                continue
            amps = abs(st.current_a)
            mean_a = amps if math.isnan(mean_a) else mean_a + alpha * (amps - mean_a)
            speed_mm_s = abs(st.velocity_rad_s) / self._rad_per_mm
            slow_for = slow_for + period_s if speed_mm_s < 0.2 * s.home_speed_mm_s else 0.0
            if (amps - mean_a >= s.home_stall_current_a or slow_for >= HOME_STALL_S
                    or amps >= self.profile.motor.rated_current_a):
                return

    def _back_off(self, direction: int, period_s: float) -> None:
        """From the end to home at the homing speed (position mode, a ramped target),
        then held there until settled (within HOME_SETTLED_MM, or HOME_SETTLE_MAX_S)."""
        s = self.settings
        steps = math.ceil(s.home_backoff_mm / (s.home_speed_mm_s * period_s))
        for k in range(steps):
            mm = -direction * s.home_backoff_mm * (1.0 - (k + 1) / steps)
            st = self._homing_status(self._position_frame(mm), period_s)
        t_end = self.clock.now() + HOME_SETTLE_MAX_S
        while self.clock.now() < t_end and not (
                abs(self.position_mm(st)) < HOME_SETTLED_MM
                and abs(st.velocity_rad_s) / self._rad_per_mm < HOME_SETTLED_MM):
            st = self._homing_status(self._position_frame(0.0), period_s)
        self.target_mm = 0.0
        if not s.min_mm <= self.position_mm(st) <= s.max_mm:
            self._latch(f"homing: backed off to {self.position_mm(st):.2f} mm, not within "
                        "the soft limits")
            raise PlatformFault(self.fault or "homing")

    def move_to(self, mm: float) -> None:
        """Command the motor's position loop to ``mm`` from home."""
        self._refuse_if_faulted()
        if self.home_rad is None:
            raise MotorError("platform not homed: home() first")
        target = self.check_target(mm)
        try:
            self.motor.send(self._position_frame(target))
        except QddError as exc:
            self._latch(f"command: {exc}")
            raise PlatformFault(self.fault or str(exc)) from exc
        self.target_mm = target

    def _position_frame(self, mm: float) -> CanFrame:
        assert self.home_rad is not None
        rad = self.home_rad + mm * self._rad_per_mm
        p, mid, s = self.profile, self.motor.motor_id, self.settings
        if p.family == "mit-v1":
            return protocol.make_mit(p, mid, MitCommand(rad, 0.0, s.mit_kp_nm_per_rad,
                                                        s.mit_kd_nm_s_per_rad, 0.0))
        deg = math.degrees(rad)
        if s.mode == "position":
            return protocol.make_position(p, mid, deg)
        erpm = p.motor.output_rad_s_to_erpm(s.speed_mm_s * self._rad_per_mm)
        accel = p.motor.output_rad_s_to_erpm(s.accel_mm_s2 * self._rad_per_mm)
        return protocol.make_position_velocity(p, mid, deg, erpm, accel)

    def update(self) -> MotorStatus:
        """Drain the bus and check the last status: too old, a motor error code, a
        position past a soft limit by more than the overtravel, or a bus error latches the
        fault (zero current sent) and raises PlatformFault."""
        self._refuse_if_faulted()
        try:
            self.motor.poll()
            st = self.motor.check(self.settings.status_timeout_s)
        except QddError as exc:
            self._latch(str(exc))
            raise PlatformFault(self.fault or str(exc)) from exc
        if self.home_rad is not None:
            s, mm = self.settings, self.position_mm(st)
            if not s.min_mm - s.overtravel_mm <= mm <= s.max_mm + s.overtravel_mm:
                self._latch(f"position {mm:.2f} mm is past the soft limits [{s.min_mm:g}, "
                            f"{s.max_mm:g}] mm by more than {s.overtravel_mm:g} mm")
                raise PlatformFault(self.fault or "overtravel")
        return st

    # --- faults and stopping ----------------------------------------------------------

    def _refuse_if_faulted(self) -> None:
        if self.fault is not None:
            raise PlatformFault(f"platform fault latched ({self.fault}): reset() first")

    def _latch(self, reason: str) -> None:
        if self.fault is None:
            self.fault = reason
        self.stop()

    def stop(self) -> bool:
        """Zero current (the motor goes limp); True if it reached the bus."""
        self.target_mm = None
        return self.motor.safe_zero()

    def reset(self, *, timeout_s: float = 1.0, period_s: float = 0.01) -> None:
        """Clear a latched fault once the motor answers healthy (zero current meanwhile).
        Home is kept: the encoder counted through the fault."""
        if self.fault is None:
            return
        try:
            first_status(self.motor, self.clock, period_s=period_s, timeout_s=timeout_s)
        except QddError as exc:
            self.stop()
            raise PlatformFault(f"reset refused: {exc} (fault stays latched: "
                                f"{self.fault})") from exc
        self.fault = None

    def close(self) -> bool:
        """Always sends zero current, faulted or not; True if it reached the bus."""
        return self.stop()

    def __enter__(self) -> TissuePlatform:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["Homing", "PlatformMode", "PlatformSettings", "TissuePlatform", "bus_ids", "check_reach",
           "encoder_range_rad", "ids_clash"]
