"""The force-tracking interlock: in contact, the force too far from its setpoint for too
long releases (issue 15); and the fault row that shows it (controller-stuck)."""

from __future__ import annotations

from qdd_appliance.config.app import load_config
from qdd_appliance.protocol import MotorStatus
from qdd_appliance.safety.checks import TRACKING_SETTLE_S
from qdd_appliance.safety.faults import Fault, Trip
from qdd_appliance.safety.interlocks import Interlocks
from qdd_appliance.safety.states import State

from .tickrecords import tick_record

CFG = load_config("configs/sim.toml")
S = CFG.safety


def _run(forces: list[float], setpoint_n: float = 5.0, state: State = State.IN_CONTACT
         ) -> list[Trip | None]:
    locks = Interlocks(S, rate_hz=1000.0, fused=False)
    out = []
    for k, f in enumerate(forces):
        st = MotorStatus(104, 0.2 + 1e-4 * k, 0.0, 0.5, 30.0, 0)
        out.append(locks.assess(tick_record(
            k * 1e-3, state, status=st, force_n=f, ft_pair_min_n=f, ft_ref_n=f,
            ft_ref_x_m=0.01, position_m=0.01, commanded_a=0.5, setpoint_n=setpoint_n)).trip)
    return out


def test_a_force_held_off_its_setpoint_releases_after_the_hold() -> None:
    settle = round(TRACKING_SETTLE_S * 1000)
    hold = round(S.force_tracking_s * 1000)
    off = 5.0 + S.force_tracking_n + 0.5
    trips = _run([5.0] * settle + [off] * (hold + 2))
    first = next(k for k, t in enumerate(trips) if t is not None)
    assert first == settle + hold  # not one tick before its time
    trip = trips[first]
    assert trip is not None and trip.fault is Fault.FORCE_TRACKING
    assert trip.action == "release" and "setpoint 5.00 N" in trip.cause


def test_the_first_second_of_contact_and_a_short_excursion_are_not_watched() -> None:
    """The approach's rise to the setpoint, and a sudden movement's spike (0.25 s)."""
    settle = round(TRACKING_SETTLE_S * 1000)
    spike = round(0.8 * S.force_tracking_s * 1000)
    assert all(t is None for t in _run([0.5] * settle + [5.0] * 100 + [12.0] * spike
                                       + [5.0] * 500))


def test_tracking_is_watched_only_in_contact() -> None:
    assert all(t is None for t in _run([0.0] * 3000, state=State.ARMED))
