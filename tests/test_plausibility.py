"""Run-time plausibility of the motor's status (issue 15's red team: a temperature of
-128 C passed, and 327 A reported while zero was commanded raised nothing)."""

from __future__ import annotations

import math

import pytest

from qdd_appliance.config.app import load_config
from qdd_appliance.protocol import MotorStatus
from qdd_appliance.safety.checks import CURRENT_MISMATCH_S
from qdd_appliance.safety.faults import Fault, Trip
from qdd_appliance.safety.interlocks import Interlocks
from qdd_appliance.safety.record import TickRecord
from qdd_appliance.safety.states import State

from .tickrecords import tick_record

CFG = load_config("configs/sim.toml")


def _assess(locks: Interlocks, t: float, status: MotorStatus, commanded_a: float,
            state: State = State.STANDBY) -> Trip | None:
    return locks.assess(_quiet(t, state, status=status, commanded_a=commanded_a)).trip


def _quiet(t: float, state: State, **kw: object) -> TickRecord:
    """A tick at rest, out of contact (no force anywhere)."""
    return tick_record(t, state, force_n=0.0, ft_pair_min_n=0.0, ft_ref_n=0.0,
                       ft_ref_x_m=0.0, position_m=0.01, **kw)


def _status(k: int, current_a: float = 0.0, temperature_c: float = 30.0) -> MotorStatus:
    return MotorStatus(104, 0.2 + 1e-4 * k, 0.0, current_a, temperature_c, 0)  # moving: not frozen


@pytest.mark.parametrize("temperature_c", [-128.0, -40.0])
def test_an_implausibly_cold_board_trips_at_once(temperature_c: float) -> None:
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=False)
    trip = _assess(locks, 0.0, _status(0, temperature_c=temperature_c), 0.0)
    assert trip is not None and trip.fault is Fault.MOTOR_ERROR
    assert "implausible" in trip.cause and f"{temperature_c:.1f} C" in trip.cause


def test_a_cool_room_is_plausible() -> None:
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=False)
    assert _assess(locks, 0.0, _status(0, temperature_c=5.0), 0.0) is None


def test_a_current_far_from_the_command_trips_after_its_debounce() -> None:
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=False)
    ticks = round(CURRENT_MISMATCH_S * 1000)
    trips = [_assess(locks, k * 1e-3, _status(k, current_a=327.0), 0.0) for k in range(ticks + 2)]
    assert all(t is None for t in trips[:ticks])  # one glitch is not enough
    last = trips[-1]
    assert last is not None and last.fault is Fault.MOTOR_ERROR
    assert "327.00 A while 0.00 A is commanded" in last.cause


def test_a_current_that_follows_its_command_is_plausible() -> None:
    """Within the band: the firmware's loop lags a changing command and saturates at
    speed (a 3 A dither at 100 Hz moves 1.9 A in a period)."""
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=False)
    for k in range(500):
        cmd = 3.0 * math.sin(2 * math.pi * 100 * k * 1e-3)
        lagged = 3.0 * math.sin(2 * math.pi * 100 * (k - 1) * 1e-3)
        assert _assess(locks, k * 1e-3, _status(k, current_a=lagged), cmd,
                       State.IN_CONTACT) is None


def test_a_second_node_answering_on_the_motors_id_trips() -> None:
    """Query-reply: one status per command at most. A node echoing statuses on the
    motor's id (a second board with the same id, frames replayed onto the bus) is found
    by the driver's count against its commands, and the interlocks trip on it."""
    from qdd_appliance.hardware.bus import BusConfig, open_bus, send_frame
    from qdd_appliance.hardware.driver import AkMotor
    from qdd_appliance.protocol import encode_reply
    from qdd_appliance.protocol.profiles import load_profile

    prof = load_profile(CFG.motor.profile)
    cfg = BusConfig("virtual", "surplus-test")
    host, other = open_bus(cfg), open_bus(cfg)
    try:
        motor = AkMotor(host, prof, 104, clock=lambda: 0.0)
        locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=False)
        frame = encode_reply(prof, _status(0))
        for k in range(10):
            motor.zero()  # one command...
            send_frame(other, frame)  # ...answered once by the motor...
            if k >= 5:
                send_frame(other, frame)  # ...and, from the sixth, by someone else too
            st = motor.poll()
            assert st is not None
            trip = locks.assess(_quiet(k * 1e-3, State.STANDBY, status=st,
                                       status_surplus=motor.status_surplus())).trip
            assert (trip is None) == (motor.status_surplus() <= 3)
        assert trip is not None and trip.fault is Fault.MOTOR_ERROR
        assert "another node answers" in trip.cause
    finally:
        host.shutdown()
        other.shutdown()


def test_a_remote_frame_does_not_end_the_drain() -> None:
    """Error and remote frames are skipped and the drain goes on: the motor's reply
    behind them is read in the same tick (a fuzz row found it left for the next)."""
    import can

    from qdd_appliance.hardware.bus import BusConfig, open_bus, send_frame
    from qdd_appliance.hardware.driver import AkMotor
    from qdd_appliance.protocol import encode_reply
    from qdd_appliance.protocol.profiles import load_profile

    prof = load_profile(CFG.motor.profile)
    cfg = BusConfig("virtual", "remote-test")
    host, other = open_bus(cfg), open_bus(cfg)
    try:
        motor = AkMotor(host, prof, 104, clock=lambda: 0.0)
        other.send(can.Message(arbitration_id=0x12, is_remote_frame=True, dlc=2,
                               is_extended_id=False))
        other.send(can.Message(arbitration_id=0x13, is_error_frame=True))
        send_frame(other, encode_reply(prof, _status(7)))
        st = motor.poll()
        assert st is not None and st.position_rad == pytest.approx(_status(7).position_rad,
                                                                  abs=2e-3)
    finally:
        host.shutdown()
        other.shutdown()
