"""The status frame's speed against the encoder's progress (issue 15: plausibility of
every status field; a speed that lies feeds the estimator a motion that is not there)."""

from __future__ import annotations

from qdd_appliance.config.app import load_config
from qdd_appliance.protocol import MotorStatus
from qdd_appliance.safety.checks import SPEED_MISMATCH_S
from qdd_appliance.safety.faults import Fault, Trip
from qdd_appliance.safety.interlocks import Interlocks
from qdd_appliance.safety.states import State

from .tickrecords import tick_record

CFG = load_config("configs/sim.toml")


def _run(status_m_s: float, encoder_m_s: float, ticks: int,
         state: State = State.IN_CONTACT) -> list[Trip | None]:
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=False)
    out = []
    for k in range(ticks):
        st = MotorStatus(104, 0.2 + 1e-4 * k, 0.0, 0.5, 30.0, 0)  # moving: not frozen
        rec = tick_record(k * 1e-3, state, status=st, motor_velocity_m_s=status_m_s,
                          encoder_speed_m_s=encoder_m_s, commanded_a=0.5)
        out.append(locks.assess(rec).trip)
    return out


def test_a_speed_the_position_does_not_show_trips_after_its_debounce() -> None:
    ticks = round(SPEED_MISMATCH_S * 1000)
    trips = _run(0.39, 0.0, ticks + 2)
    assert all(t is None for t in trips[:ticks])
    last = trips[-1]
    assert last is not None and last.fault is Fault.MOTOR_ERROR
    assert "390 mm/s" in last.cause and "implausible" in last.cause


def test_speeds_that_agree_within_the_band_are_plausible() -> None:
    """The encoder's progress lags the frame's speed by ~5 ms and the rotor rings on the
    belt at contact: 124 mm/s apart (-109 against 15, seen in real time) is inside the
    band (150 mm/s + half the faster)."""
    assert all(t is None for t in _run(-0.109, 0.015, 100))
    assert all(t is None for t in _run(0.060, 0.040, 100))
    assert all(t is None for t in _run(-0.010, 0.0, 100))


def test_a_brief_mismatch_is_not_a_trip() -> None:
    ticks = round(SPEED_MISMATCH_S * 1000) - 2
    assert all(t is None for t in _run(0.39, 0.0, ticks))


def test_out_of_service_the_speed_is_not_judged() -> None:
    """In STANDBY nothing is sent: the probe may be pushed by hand, the window stale."""
    assert all(t is None for t in _run(0.39, 0.0, 100, State.STANDBY))
