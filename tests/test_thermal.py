"""The winding's i2t model (safety/thermal.py) and the interlocks around it."""

from __future__ import annotations

import math

from qdd_appliance.config.app import load_config
from qdd_appliance.protocol import MotorStatus
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.faults import Fault, Trip
from qdd_appliance.safety.interlocks import Interlocks
from qdd_appliance.safety.record import TickRecord
from qdd_appliance.safety.thermal import DERATE_FROM, I2t

from .tickrecords import tick_record

CFG = load_config("configs/sim.toml")
PROF = load_profile(CFG.motor.profile)
RATED, PEAK = PROF.motor.rated_current_a, PROF.motor.peak_current_a


def test_the_rated_current_never_heats_the_model() -> None:
    m = I2t(RATED, PEAK, 2.0)
    for k in range(100_000):
        m.update(k * 1e-3, RATED)
    assert m.energy == 0.0 and m.cap_a() == math.inf


def test_the_peak_current_is_allowed_for_peak_s_and_derated_before() -> None:
    m = I2t(RATED, PEAK, 2.0)
    t = 0.0
    while m.cap_a() == math.inf:
        t += 1e-3
        m.update(t, PEAK)
    assert abs(t - DERATE_FROM * 2.0) < 0.01  # the limit starts to fall at 70 % of 2 s
    while m.fraction < 1.0:
        t += 1e-3
        m.update(t, PEAK)
    assert abs(t - 2.0) < 0.01
    assert m.cap_a() == RATED  # at the allowance, only the rated current is left


def _record(t: float, current_a: float, k: int) -> TickRecord:
    st = MotorStatus(104, 0.2 + 1e-4 * k, 0.0, current_a, 30.0, 0)
    return tick_record(t, status=st, position_m=0.01, ft_ref_x_m=0.01, commanded_a=current_a)


def _assess(locks: Interlocks, t: float, current_a: float, k: int) -> Trip | None:
    return locks.assess(_record(t, current_a, k)).trip


def _locks() -> Interlocks:
    return Interlocks(CFG.safety, rate_hz=1000.0, fused=False,
                      rated_current_a=RATED, peak_current_a=PEAK)


def test_a_motor_held_at_the_limit_is_derated_and_never_reaches_the_trip() -> None:
    """A stalled probe asking 6 A for a minute: the interlocks' own limit follows the
    winding down toward the rated current; the model never reaches its allowance."""
    locks = _locks()
    amps, derated_at = 6.0, math.nan
    for k in range(60_000):
        t = k * 1e-3
        rec = _record(t, amps, k)
        limits = locks.assess(rec)
        assert limits.trip is None
        amps = locks.limit_current(6.0, limits, rec, max_a=6.0)
        if amps < 6.0 and math.isnan(derated_at):
            derated_at = t
            assert locks.warnings & Fault.TEMP_DERATE
    assert 5.0 < derated_at < 15.0
    assert RATED < amps < 4.5 and locks.i2t.fraction < 1.0


def test_a_current_past_the_limit_trips_the_winding() -> None:
    """A motor that draws the peak although it is limited (a bypassed limit, a shorted
    phase): past the allowance the interlock trips OVER_TEMP."""
    locks = _locks()
    trip = None
    for k in range(3000):
        trip = _assess(locks, k * 1e-3, PEAK, k)
        if trip is not None:
            break
    assert trip is not None and trip.fault is Fault.OVER_TEMP and "i2t" in trip.cause
    assert abs(k * 1e-3 - CFG.safety.i2t_peak_s) < 0.01


def test_a_fault_reset_keeps_the_windings_heat() -> None:
    locks = _locks()
    for k in range(1500):
        _assess(locks, k * 1e-3, PEAK, k)
    heat = locks.i2t.energy
    locks.reset(1.5)
    assert locks.i2t.energy == heat > 0
