"""HIGH_LATENCY2 (MAVLink common, #235) for the appliance: what ArduPilot and PX4 send
over Iridium, so a stock ground station (MAVProxy, QGroundControl, pymavlink with the
common dialect alone) decodes the appliance's summary.

The vehicle fields mean what they can for an actuator: ``type`` MAV_TYPE_SERVO and
``autopilot`` MAV_AUTOPILOT_INVALID, as the HEARTBEAT; ``custom_mode`` the QDD_STATE;
``temperature_air`` the motor's driver-board temperature (C); ``failure_flags`` the latched
faults mapped to HL_FAILURE_FLAG (:data:`HL_FAILURES`); ``custom0..2`` the force
setpoint, the interval's mean and its maximum in 0.2 N steps (int8: -25.4..25.4 N,
beyond the 20 N hard ceiling). Position, heading, speed, throttle and battery are not
ours: 0,
or the field's "unknown". QDD_HIGH_LATENCY (exact values, the last event and command)
goes out beside it.
"""

from __future__ import annotations

import math

from .builders import QDD_STATES, require, uint
from .dialect import qdd as mav2
from .frames import boot_ms

#: custom0..2 count force in these steps (N).
FORCE_STEP_N = 0.2

#: Each HL_FAILURE_FLAG a ground station shows, and the QDD faults it stands for.
HL_FAILURES: tuple[tuple[int, int], ...] = (
    (mav2.HL_FAILURE_FLAG_MISSION, mav2.QDD_FAULT_FORCE_LIMIT | mav2.QDD_FAULT_FORCE_RATE
     | mav2.QDD_FAULT_FORCE_TRACKING | mav2.QDD_FAULT_SOFTWARE | mav2.QDD_FAULT_CONFIG),
    (mav2.HL_FAILURE_FLAG_GEOFENCE, mav2.QDD_FAULT_TRAVEL | mav2.QDD_FAULT_VELOCITY),
    (mav2.HL_FAILURE_FLAG_ENGINE, mav2.QDD_FAULT_OVER_TEMP | mav2.QDD_FAULT_TEMP_DERATE
     | mav2.QDD_FAULT_MOTOR_ERROR | mav2.QDD_FAULT_STATUS_TIMEOUT | mav2.QDD_FAULT_STATUS_FROZEN
     | mav2.QDD_FAULT_BUS_ERROR),
    (mav2.HL_FAILURE_FLAG_ESTIMATOR, mav2.QDD_FAULT_ESTIMATOR | mav2.QDD_FAULT_FT_DISAGREE
     | mav2.QDD_FAULT_FT_DROPOUT | mav2.QDD_FAULT_DEADLINES),
    (mav2.HL_FAILURE_FLAG_OFFBOARD_LINK, mav2.QDD_FAULT_LINK_LOSS),
    (mav2.HL_FAILURE_FLAG_RC_RECEIVER, mav2.QDD_FAULT_ESTOP),
    (mav2.HL_FAILURE_FLAG_3D_ACCEL, mav2.QDD_FAULT_SELFTEST),
)
_KNOWN = sum(mask for _, mask in HL_FAILURES)


def failure_flags(faults: int) -> int:
    """The HL_FAILURE_FLAG bits for QDD fault ``faults`` (unknown bits: MISSION)."""
    out = 0 if faults & ~_KNOWN == 0 else mav2.HL_FAILURE_FLAG_MISSION
    for flag, mask in HL_FAILURES:
        if faults & mask:
            out |= flag
    return out


def _int8(value: float, scale: float, invalid: int = 0) -> int:
    if not math.isfinite(value):
        return invalid
    return max(-127, min(127, round(value * scale)))


def high_latency2(t_s: float, *, state: int, faults: int, force_setpoint: float,
                  force_mean: float, force_max: float,
                  temperature_c: float) -> mav2.MAVLink_high_latency2_message:
    """HIGH_LATENCY2 from plain values (N, C, A); NaN is 'unknown' (0, or -128 for the
    temperature)."""
    require(state in QDD_STATES, f"state {state!r} is not a QDD_STATE")
    steps = 1.0 / FORCE_STEP_N
    return mav2.MAVLink_high_latency2_message(
        timestamp=boot_ms(t_s), type=mav2.MAV_TYPE_SERVO, autopilot=mav2.MAV_AUTOPILOT_INVALID,
        custom_mode=uint(state, 16, "state"), latitude=0, longitude=0, altitude=0,
        target_altitude=0, heading=0, target_heading=0, target_distance=0, throttle=0,
        airspeed=0, airspeed_sp=0, groundspeed=0, windspeed=0, wind_heading=0, eph=0, epv=0,
        temperature_air=_int8(temperature_c, 1.0, -128), climb_rate=0, battery=-1, wp_num=0,
        failure_flags=failure_flags(faults), custom0=_int8(force_setpoint, steps),
        custom1=_int8(force_mean, steps), custom2=_int8(force_max, steps))


__all__ = ["FORCE_STEP_N", "HL_FAILURES", "failure_flags", "high_latency2"]
