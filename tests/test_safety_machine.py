"""The state machine, the interlocks and the safety limits, with plain values."""

from __future__ import annotations

import math

import pytest

from qdd_appliance.config.app import check_config
from qdd_appliance.protocol import MotorStatus
from qdd_appliance.safety.faults import Fault, Trip
from qdd_appliance.safety.interlocks import Interlocks
from qdd_appliance.safety.limits import SafetyConfig
from qdd_appliance.safety.machine import SafetyMachine
from qdd_appliance.safety.record import CLEAR
from qdd_appliance.safety.states import MAV_STATE, State

from .tickrecords import tick_record

SIM = "configs/sim.toml"


def _booted() -> SafetyMachine:
    m = SafetyMachine()
    m.booted(0.0, None)
    return m


def test_boot_to_standby_or_fault() -> None:
    assert _booted().state is State.STANDBY
    m = SafetyMachine()
    m.booted(0.0, "motor 104 did not answer")
    assert m.state is State.FAULT and m.faults & Fault.SELFTEST


def test_normal_cycle_and_events() -> None:
    m = _booted()
    assert m.arm(1.0).accepted and m.state is State.ARMED and m.energised
    m.contact(2.0, 0.7)
    assert m.release(3.0).accepted and m.state is State.RELEASING
    m.released(4.0, "released")
    assert m.state is State.STANDBY and not m.energised
    assert [(e.from_state, e.to_state) for e in m.events] == [
        (State.BOOT, State.STANDBY), (State.STANDBY, State.ARMED),
        (State.ARMED, State.IN_CONTACT), (State.IN_CONTACT, State.RELEASING),
        (State.RELEASING, State.STANDBY)]
    assert [e.seq for e in m.events] == [0, 1, 2, 3, 4]


def test_commands_refused_with_reasons() -> None:
    m = _booted()
    assert m.release(1.0).reason == "release needs ARMED or IN_CONTACT, appliance is STANDBY"
    assert m.reset(1.0, None).reason == "reset needs FAULT, appliance is STANDBY"
    assert m.arm(1.0, "probe outside travel").reason == "probe outside travel"
    assert m.state is State.STANDBY
    m.arm(1.0)
    assert m.arm(2.0).reason == "arm needs STANDBY, appliance is ARMED"


@pytest.mark.parametrize("state", list(State))
def test_emergency_stop_from_any_state(state: State) -> None:
    m = SafetyMachine()
    m.state = state
    assert m.estop(1.0).accepted
    assert m.state is State.FAULT and m.faults & Fault.ESTOP
    assert m.mav_state == 6  # MAV_STATE_EMERGENCY


def test_fault_is_latched_until_the_cause_clears() -> None:
    m = _booted()
    m.arm(1.0)
    m.trip(Trip(Fault.MOTOR_ERROR, "motor reports error 1"), 2.0)
    assert m.state is State.FAULT and m.mav_state == MAV_STATE[State.FAULT] == 5
    assert not m.arm(3.0).accepted
    refused = m.reset(3.0, "motor still reports error 1")
    assert not refused.accepted and "cause not cleared" in refused.reason
    assert m.state is State.FAULT
    assert m.reset(4.0, None).accepted and m.state is State.STANDBY and not m.faults


def test_release_trip_ramps_in_releasing_then_latches() -> None:
    m = _booted()
    m.arm(1.0)
    m.contact(1.5, 1.0)
    m.trip(Trip(Fault.FT_DROPOUT, "no FT300 sample", action="release"), 2.0)
    assert m.state is State.RELEASING and m.pending is not None
    assert m.release(2.1).accepted and m.pending is not None  # nothing else to release
    m.latch_pending(2.2)
    assert m.state is State.FAULT and m.faults & Fault.FT_DROPOUT


def test_zero_trip_overrides_a_pending_release() -> None:
    m = _booted()
    m.arm(1.0)
    m.trip(Trip(Fault.FT_DROPOUT, "ft", action="release"), 2.0)
    m.trip(Trip(Fault.FORCE_LIMIT, "force"), 2.1)
    assert m.state is State.FAULT and m.pending is None
    assert m.faults == Fault.FT_DROPOUT | Fault.FORCE_LIMIT


def _assess(il: Interlocks, now: float, **kw: object) -> Trip | None:
    return il.assess(tick_record(now, **kw)).trip


def test_interlocks_each_trip_with_a_reason() -> None:
    il = Interlocks(SafetyConfig(), rate_hz=1000.0, fused=True)
    assert _assess(il, 0.0) is None
    cases = {
        Fault.FORCE_LIMIT: dict(force_n=15.5),
        Fault.STATUS_TIMEOUT: dict(status_age_s=0.051),
        Fault.MOTOR_ERROR: dict(status=MotorStatus(104, 0.0, 0.0, 0.5, 30.0, 3)),
        Fault.OVER_TEMP: dict(status=MotorStatus(104, 0.0, 0.0, 0.5, 80.0, 0)),
        Fault.TRAVEL: dict(position_m=0.0495, ft_ref_x_m=0.0495),
        Fault.ESTIMATOR: dict(estimator_ok=False),
        Fault.FT_DROPOUT: dict(ft_age_s=0.2),
    }
    for fault, kw in cases.items():
        il.reset()
        trip = _assess(il, 0.0, **kw)
        assert trip is not None and trip.fault is fault, (fault, trip)
        assert trip.cause


def test_stopping_bound_trips_before_the_force_gets_there() -> None:
    il = Interlocks(SafetyConfig(), rate_hz=1000.0, fused=True, moving_mass_kg=0.68)
    # 12 N now, moving out at 0.15 m/s: stopping adds 0.15 * sqrt(1500 * 0.68) = 4.8 N
    trip = _assess(il, 0.0, force_n=12.0, ft_ref_n=12.0, ft_pair_min_n=12.0,
                   velocity_m_s=0.15)
    assert trip is not None and trip.fault is Fault.FORCE_LIMIT and trip.value > 15.0
    # the same speed inward is no danger; 12 N moving out slowly is within the band: governed
    assert _assess(il, 0.0, force_n=12.0, ft_ref_n=12.0, velocity_m_s=-0.15) is None
    rec = tick_record(0.0, force_n=12.5, ft_ref_n=12.5, ft_pair_min_n=12.5, velocity_m_s=0.02)
    limits = il.assess(rec)
    assert limits.trip is None and limits.push_cap_a < math.inf
    assert il.limit_current(3.0, limits, rec, max_a=6.0) == limits.push_cap_a


def test_current_beyond_the_limit_only_as_far_as_damping_takes_it() -> None:
    kf, c = 9.7, 464.0
    il = Interlocks(SafetyConfig(), rate_hz=1000.0, fused=True, force_per_amp=kf,
                    damping_n_s_per_m=c)

    def lim(amps: float, v: float, motor: float | None = None, enc: float | None = None
            ) -> float:
        rec = tick_record(0.0, velocity_m_s=v, motor_velocity_m_s=v if motor is None else motor,
                          encoder_speed_m_s=v if enc is None else enc)
        return il.limit_current(amps, CLEAR, rec, max_a=6.0, peak_a=10.0)

    assert lim(9.0, 0.0) == 6.0 and lim(-9.0, 0.0) == -6.0  # standstill: the plain limit
    assert lim(9.0, 0.05) == pytest.approx(6.0 + c * 0.05 / kf)  # with the motion: c v / Kf
    assert lim(-9.0, -0.05) == pytest.approx(-(6.0 + c * 0.05 / kf))
    assert lim(9.0, -0.05) == 6.0  # against the motion: none
    assert lim(20.0, 0.2) == 10.0  # never past the peak
    assert lim(9.0, 0.05, enc=0.0) == 6.0  # a frozen status: the encoder stands still
    assert lim(9.0, 0.05, motor=0.01) == pytest.approx(6.0 + c * 0.01 / kf)  # the smallest
    rec = tick_record(0.0, velocity_m_s=0.05)
    assert il.limit_current(9.0, CLEAR, rec, max_a=6.0) == 6.0  # no peak


def test_the_limit_takes_the_assessment_it_depends_on() -> None:
    """The limits travel with the assessment: a later assessment of another tick does not
    change what an earlier tick's limit gives (there is no order to get wrong)."""
    il = Interlocks(SafetyConfig(), rate_hz=1000.0, fused=False)
    hot = tick_record(0.0, status=MotorStatus(104, 0.0, 0.0, 0.5, 75.0, 0))
    derated = il.assess(hot)
    assert il.assess(tick_record(0.001)) is CLEAR  # cool again: a quiet tick allocates nothing
    assert il.limit_current(4.0, derated, hot, max_a=6.0) == pytest.approx(3.0)
    assert il.limit_current(4.0, CLEAR, hot, max_a=6.0) == 4.0


def test_temperature_derates_before_it_trips() -> None:
    il = Interlocks(SafetyConfig(), rate_hz=1000.0, fused=False)
    rec = tick_record(0.0, status=MotorStatus(104, 0.0, 0.0, 0.5, 75.0, 0))
    limits = il.assess(rec)
    assert limits.trip is None
    assert limits.derate == pytest.approx(0.5) and il.warnings & Fault.TEMP_DERATE
    assert il.limit_current(4.0, limits, rec, max_a=6.0) == pytest.approx(3.0)


def test_debounced_interlocks_need_time() -> None:
    il = Interlocks(SafetyConfig(), rate_hz=1000.0, fused=True)
    assert _assess(il, 0.0, velocity_m_s=0.3) is None
    trip = _assess(il, 0.004, velocity_m_s=0.3)
    assert trip is not None and trip.fault is Fault.VELOCITY
    il.reset()
    assert _assess(il, 0.0, residual_n=6.0) is None
    assert _assess(il, 0.06, residual_n=6.0) is not None


def test_encoder_glitches_are_dropped_then_trip() -> None:
    il = Interlocks(SafetyConfig(), rate_hz=1000.0, fused=False)
    assert il.encoder_plausible(0.020)
    assert not il.encoder_plausible(0.170)  # 150 mm in a millisecond
    assert il.encoder_plausible(0.0201)
    for _ in range(3):
        il.encoder_plausible(0.3)
    trip = _assess(il, 0.0)
    assert trip is not None and trip.fault is Fault.TRAVEL and "encoder" in trip.cause


@pytest.mark.parametrize(("setting", "key"), [
    ("safety.force_limit_n=25", "safety.force_limit_n"),
    ("safety.travel_max_m=0.06", "safety.travel_max_m"),
    ("safety.travel_min_m=-0.01", "safety.travel_min_m"),
    ("safety.temp_trip_c=120", "safety.temp_trip_c"),
    ("safety.status_timeout_periods=10000", "safety.status_timeout_periods"),
    ("safety.link_loss_policy=ignore", "safety.link_loss_policy"),
    ("safety.tissue_stiffness_max_n_per_m=1", "safety.tissue_stiffness_max_n_per_m"),
])
def test_config_past_a_ceiling_is_refused_naming_the_key(setting: str, key: str) -> None:
    problems = check_config(SIM, env={}, overrides=[setting])
    assert [p.key for p in problems] == [key], problems
