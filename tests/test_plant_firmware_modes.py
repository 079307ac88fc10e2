"""The emulated AK firmware's control modes, through a virtual CAN bus and the real driver,
in lockstep: the servo modes, the command timeout, MIT V1 and MIT V3.

The bench fixture is in tests/firmwarehelp.py; one tick = 1 ms of simulated time.
"""

from __future__ import annotations

import math

import pytest

from qdd_appliance import protocol
from qdd_appliance.hardware.driver import CommandRangeError
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.protocol import (
    MitCommand,
    MitSpecial,
    make_current,
    make_current_brake,
    make_duty,
    make_mit,
    make_position,
    make_position_velocity,
    make_rpm,
    make_set_origin,
    make_special,
)

from .firmwarehelp import make_bench_fixture  # noqa: F401 (the make_bench fixture)
from .plantbench import DT, FREE_MID, SERVO_ID, MakeBench

# --- servo modes -----------------------------------------------------------------------------


@pytest.mark.parametrize("duty", [0.02, -0.02])
def test_duty_mode_turns_the_right_way(make_bench: MakeBench, duty: float) -> None:
    b = make_bench(**FREE_MID)
    deg0 = b.out_deg
    b.run(30, make_duty(b.profile, SERVO_ID, duty))
    st = b.motor.last_status
    assert st is not None
    assert math.copysign(1.0, st.velocity_rad_s) == math.copysign(1.0, duty)
    assert abs(st.velocity_rad_s) > 0.3
    assert (b.out_deg - deg0) * duty > 0
    assert b.plant.firmware.mode == "duty"
    # back-EMF: at speed the current is below the stall current duty * V / R
    stall = abs(duty) * 24.0 / PlantParams().phase_resistance_ohm
    assert abs(b.plant.state.current_a) < 0.8 * stall


def test_rpm_mode_reaches_the_commanded_speed(make_bench: MakeBench) -> None:
    b = make_bench(**dict(FREE_MID, start_position_m=0.002))
    erpm = 300.0
    target = erpm * 2 * math.pi / (60 * 14 * 6)  # output rad/s
    assert target == pytest.approx(b.profile.motor.erpm_to_output_rad_s(erpm))
    b.run(1000, make_rpm(b.profile, SERVO_ID, erpm))
    st = b.motor.last_status
    assert st is not None
    assert st.velocity_rad_s == pytest.approx(target, rel=0.1)
    assert b.plant.state.omega / 6.0 == pytest.approx(target, rel=0.1)
    # a different speed gives a different velocity: the loop follows its set-point
    b2 = make_bench(**dict(FREE_MID, start_position_m=0.002))
    b2.run(1000, make_rpm(b2.profile, SERVO_ID, erpm / 2))
    assert b2.plant.state.omega / 6.0 == pytest.approx(target / 2, rel=0.15)


@pytest.mark.parametrize("target_deg", [40.0, 22.0])
def test_position_mode_reaches_the_angle(make_bench: MakeBench, target_deg: float) -> None:
    b = make_bench(**FREE_MID)
    assert abs(b.out_deg - target_deg) > 8.0
    b.run(1000, make_position(b.profile, SERVO_ID, target_deg))
    assert b.out_deg == pytest.approx(target_deg, abs=0.5)
    st = b.motor.last_status
    assert st is not None
    assert math.degrees(st.position_rad) == pytest.approx(target_deg, abs=0.5)


def test_position_velocity_mode_reaches_target_at_limited_speed(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    erpm = 300.0
    vmax = b.profile.motor.erpm_to_output_rad_s(erpm)
    target_deg = 20.0
    b.run(1500, make_position_velocity(b.profile, SERVO_ID, target_deg, erpm, 3000.0))
    assert b.out_deg == pytest.approx(target_deg, abs=1.0)
    assert b.plant.firmware.pv_pos == pytest.approx(math.radians(target_deg))  # profile done
    speeds = [abs(s.velocity_rad_s) for s in b.statuses]
    assert max(speeds) > 0.5 * vmax  # it moved ...
    assert max(speeds) < 1.3 * vmax  # ... no faster than the speed limit allows


def test_current_brake_slows_a_moving_motor(make_bench: MakeBench) -> None:
    low_friction = dict(FREE_MID, start_position_m=0.010, gearbox_coulomb_n=0.2,
                        rail_coulomb_n=0.05, motor_damping_nm_s_per_rad=0.003)
    coast, brake = make_bench(**low_friction), make_bench(**low_friction)
    for b in (coast, brake):
        b.run(40, 1.0)
    w0 = brake.plant.state.omega
    assert w0 > 5.0
    coast.run(10, 0.0)
    n = len(brake.statuses)
    brake.run(10, make_current_brake(brake.profile, SERVO_ID, 5.0))
    assert brake.plant.firmware.mode == "brake"
    # the brake current opposes the motion, within the commanded limit
    currents = [st.current_a for st in brake.statuses[n:]]
    assert min(currents) < -1.0
    assert min(currents) > -5.0 - 0.1
    assert abs(brake.plant.state.omega) < 0.2 * w0
    assert abs(brake.plant.state.omega) < 0.5 * abs(coast.plant.state.omega)


def test_set_origin_zeroes_the_reported_position(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(5, 0.0)
    st = b.motor.last_status
    assert st is not None and math.degrees(st.position_rad) > 20.0
    b.run(1, make_set_origin(b.profile, SERVO_ID, 0))
    st = b.motor.last_status
    assert st is not None and abs(math.degrees(st.position_rad)) <= 0.05
    b.run(20, 0.0)
    st = b.motor.last_status
    assert st is not None and abs(math.degrees(st.position_rad)) <= 0.05
    # positions are now relative to the new origin
    b.run(500, make_position(b.profile, SERVO_ID, -5.0))
    assert b.out_deg == pytest.approx(-5.0, abs=0.5)
    st = b.motor.last_status
    assert st is not None and math.degrees(st.position_rad) == pytest.approx(-5.0, abs=0.5)


def test_current_is_limited_to_the_peak_current(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    with pytest.raises(CommandRangeError):
        b.motor.command_current(30.0)  # the driver refuses ...
    b.run(20, make_current(b.profile, SERVO_ID, 30.0))  # ... the firmware saturates
    assert b.plant.state.current_a == pytest.approx(b.profile.motor.peak_current_a, rel=1e-3)


# --- command timeout ------------------------------------------------------------------------


def test_command_timeout_stops_the_motor(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    timeout_s = b.profile.command_timeout_ms / 1000.0
    assert timeout_s == 1.0
    b.run(10, 1.0)
    t_last = b.clock.now() - DT  # when the last command was sent
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-3)
    while b.clock.now() < t_last + timeout_s - 0.01:
        b.tick()
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-3)  # not early
    assert b.plant.firmware.counters.timeouts == 0
    while b.clock.now() < t_last + timeout_s + 0.005:
        b.tick()
    assert abs(b.plant.state.current_a) < 0.01
    assert b.plant.firmware.counters.timeouts == 1
    assert b.plant.firmware.mode == "idle"
    b.run(100)
    assert b.plant.firmware.counters.timeouts == 1  # counted once


def test_commands_keep_the_timeout_from_firing(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(1300, 0.5)
    assert b.plant.firmware.counters.timeouts == 0
    assert b.plant.state.current_a == pytest.approx(0.5, abs=1e-3)


# --- MIT V1 -----------------------------------------------------------------------------------


def test_mit_v1_enter_torque_exit(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-mit-v1", 1, **FREE_MID)
    assert b.plant.firmware.motor_id == 1
    x0 = b.plant.state.x
    b.run(50, 1.0)  # torque commands before ENTER
    assert b.plant.state.current_a == 0.0
    assert b.plant.state.x == x0
    assert b.motor.counters.status == 50  # it still answers
    b.run(1, make_special(b.profile, 1, MitSpecial.ENTER))
    b.run(50, 1.0)
    assert b.plant.state.current_a == pytest.approx(1.0, abs=0.01)
    assert b.plant.state.x > x0 + 5e-4
    st = b.motor.last_status
    assert st is not None and st.current_a == pytest.approx(1.0, abs=0.1)
    assert st.velocity_rad_s > 0.1
    b.run(1, make_special(b.profile, 1, MitSpecial.EXIT))
    b.run(30, 1.0)  # torque commands after EXIT
    assert abs(b.plant.state.current_a) < 1e-9
    assert b.plant.state.omega == 0.0  # friction stopped it
    x1 = b.plant.state.x
    b.run(20, 1.0)
    # the body still rings on its PLA frame for a while, and the carriage, held by rail
    # stiction on a belt spring, sways with it by a fraction of a micrometre
    assert b.plant.state.x == pytest.approx(x1, abs=1e-6)


def test_mit_v1_reply_on_standard_id_zero_with_motor_id_in_d0(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-mit-v1", 1, **FREE_MID)
    b.send(make_special(b.profile, 1, MitSpecial.ENTER))
    b.clock.advance(DT)
    frames = b.raw_frames()
    assert len(frames) == 1
    f = frames[0]
    assert f.arbitration_id == 0 and not f.is_extended
    assert f.data[0] == 1
    st = b.motor.handle(f, b.clock.now())
    assert st is not None and st.motor_id == 1
    assert st.position_rad == pytest.approx(math.radians(b.out_deg), abs=1e-3)
    assert st.temperature_c == 25.0


def test_mit_v1_set_zero_zeroes_and_goes_quiet(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-mit-v1", 1, **FREE_MID)
    b.run(1, make_special(b.profile, 1, MitSpecial.ENTER))
    st = b.motor.last_status
    assert st is not None and st.position_rad > 0.4
    n0 = b.motor.counters.status
    b.run(1, make_special(b.profile, 1, MitSpecial.SET_ZERO))
    b.run(980, 0.0)
    assert b.motor.counters.status == n0  # silent for ~1 s
    b.run(30, 0.0)
    assert b.motor.counters.status > n0  # answering again
    st = b.motor.last_status
    assert st is not None and abs(st.position_rad) < 2e-3
    assert abs(b.out_deg) < 0.1


def test_mit_v1_has_no_command_timeout(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-mit-v1", 1, **FREE_MID)
    b.run(1, make_special(b.profile, 1, MitSpecial.ENTER))
    b.run(5, make_mit(b.profile, 1, MitCommand(0.0, 0.0, 0.0, 0.0, 0.2)))
    b.run(1200)
    assert b.plant.firmware.counters.timeouts == 0
    # 0.2 Nm at the output, within one 12-bit torque code (30 Nm / 4095)
    assert b.plant.state.current_a == pytest.approx(0.2 / (0.078 * 6), abs=0.02)


# --- MIT V3 -----------------------------------------------------------------------------------


def test_mit_v3_command_and_servo_format_feedback(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-mit-v3", SERVO_ID, **FREE_MID)
    x0 = b.plant.state.x
    cmd = protocol.make_current_command(b.profile, SERVO_ID, 1.0)
    assert cmd.arbitration_id == 0x868 and cmd.is_extended
    b.send(cmd)
    b.clock.advance(DT)
    frames = b.raw_frames()
    assert len(frames) == 1
    assert frames[0].arbitration_id == 0x2968 and frames[0].is_extended
    assert len(frames[0].data) == 8
    assert b.motor.handle(frames[0], b.clock.now()) is not None
    b.run(50, 1.0)  # no ENTER needed on V3
    assert b.plant.state.current_a == pytest.approx(1.0, abs=0.01)
    assert b.plant.state.x > x0 + 5e-4
    st = b.motor.last_status
    assert st is not None and st.motor_id == SERVO_ID
    assert st.current_a == pytest.approx(1.0, abs=0.1)
    assert st.velocity_rad_s > 0.1


def test_mit_v3_impedance_holds_a_position(make_bench: MakeBench) -> None:
    b = make_bench("ak60-6-mit-v3", SERVO_ID, **FREE_MID)
    p0 = math.radians(b.out_deg)
    cmd = make_mit(b.profile, SERVO_ID, MitCommand(p0 + 0.2, 0.0, 20.0, 0.5, 0.0))
    b.run(500, cmd)
    assert math.radians(b.out_deg) == pytest.approx(p0 + 0.2, abs=0.02)
    b.run(1300)  # V3 has the servo firmware's 1 s timeout
    assert b.plant.firmware.counters.timeouts == 1
    assert abs(b.plant.state.current_a) < 1e-9
