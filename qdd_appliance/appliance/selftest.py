"""BOOT's self-test: the bus is up, the motor answers in the profile's format, its
status is sane, and the profile lets the motor stop by itself if this host dies.

It sends zero current once a control period and reads what comes back, for at most
``safety.boot_timeout_s``; with ``safety.verify_firmware_timeout`` it then checks the
motor's own command timeout with a small current toward home (the only non-zero
command BOOT sends). The first problem found is the answer; None means STANDBY may
begin.
"""

from __future__ import annotations

import math

from ..clock import Clock
from ..errors import BusError
from ..hardware.bus import recv_frame
from ..hardware.driver import AkMotor
from ..protocol import CanFrame, make_current_command
from ..safety.limits import SafetyConfig

SERVO_STATUS_BASE = 0x29 << 8  # servo-family status ids: 0x29 << 8 | motor id
PROBE_A = 0.3  # the firmware-timeout check's current, toward home (about 2.9 N)
TIMEOUT_MARGIN_S = 0.1


def self_test(motor: AkMotor, clock: Clock, cfg: SafetyConfig, *, period_s: float) -> str | None:
    """None if the motor is fit to arm, else what is wrong (for the FAULT event)."""
    prof = motor.profile
    if cfg.require_firmware_timeout and prof.command_timeout_ms == 0:
        return (f"profile {prof.name} has no firmware command timeout, so the motor would "
                f"hold its last command if this host died; set the motor's timeout and the "
                f"profile's timeout.command_timeout_ms, or safety.require_firmware_timeout "
                f"= false")
    deadline = clock.now() + cfg.boot_timeout_s
    foreign_family = ""
    while clock.now() < deadline:
        try:
            motor.zero()
        except BusError as exc:
            return f"bus: {exc}"
        clock.sleep_until(clock.now() + period_s)
        try:
            while (got := recv_frame(motor.bus, 0.0)) is not None:
                if motor.handle(*got) is None:
                    foreign_family = foreign_family or _other_family(motor, got[0])
        except BusError as exc:
            return f"bus: {exc}"
        if motor.last_status is not None:
            problem = _sane(motor, cfg)
            if problem is None and cfg.verify_firmware_timeout:
                problem = _timeout_check(motor, clock, cfg, period_s)
            return problem
    if foreign_family:
        return (f"motor {motor.motor_id} answers in {foreign_family} format; profile "
                f"{prof.name} expects {prof.family}")
    return (f"motor {motor.motor_id} did not answer within {cfg.boot_timeout_s * 1000:.0f} ms "
            f"(profile {prof.name}, reply id 0x{motor.reply_id:X})")


def _other_family(motor: AkMotor, frame: CanFrame) -> str:
    """The protocol family a frame of our motor's suggests, if not ours."""
    mid, fam = motor.motor_id, motor.profile.family
    if frame.is_extended and frame.arbitration_id == SERVO_STATUS_BASE | mid and fam != "servo":
        return "servo"
    if (not frame.is_extended and frame.data and frame.data[0] == mid
            and frame.arbitration_id != mid and fam == "servo"):
        return "MIT"
    return ""


def _timeout_check(motor: AkMotor, clock: Clock, cfg: SafetyConfig,
                   period_s: float) -> str | None:
    """The motor's own command timeout, checked rather than trusted: PROBE_A toward home
    (the probe is pushed away from the patient), then silence for the profile's timeout
    and a margin, then zero. Its reply carries the current the silence left: about
    zero if the firmware's timeout acted, PROBE_A if the motor would hold its last
    command when this host dies."""
    prof = motor.profile
    wait_s = prof.command_timeout_ms / 1000.0 + TIMEOUT_MARGIN_S
    try:
        motor.send(make_current_command(prof, motor.motor_id, -PROBE_A))
        clock.sleep_until(clock.now() + wait_s)
        motor.poll(0.0)  # the reply to the probe is not the answer
        motor.zero()
        clock.sleep_until(clock.now() + period_s)
        st = motor.poll(0.0)
    except BusError as exc:
        return f"bus: {exc}"
    if st is None:
        return "the motor did not answer the zero after the firmware-timeout check"
    if abs(st.current_a) > PROBE_A / 2.0:
        return (f"the motor still carried {st.current_a:+.2f} A {wait_s:.2f} s after its last "
                f"command: its own timeout is not the profile's {prof.command_timeout_ms} ms "
                f"(safety.verify_firmware_timeout)")
    return None


def _sane(motor: AkMotor, cfg: SafetyConfig) -> str | None:
    st = motor.last_status
    assert st is not None
    if st.error_code:
        return f"motor reports error {st.error_code}: {motor.profile.error_name(st.error_code)}"
    if not math.isfinite(st.temperature_c) or not -20.0 <= st.temperature_c < cfg.temp_derate_c:
        return (f"motor temperature {st.temperature_c:.1f} C outside -20 .. "
                f"{cfg.temp_derate_c:g} C (safety.temp_derate_c)")
    if not all(math.isfinite(v) for v in (st.position_rad, st.velocity_rad_s, st.current_a)):
        return "motor status carries non-finite values"
    if abs(st.current_a) > 0.5:
        return f"motor reports {st.current_a:+.2f} A while commanded zero"
    return None


__all__ = ["self_test"]
