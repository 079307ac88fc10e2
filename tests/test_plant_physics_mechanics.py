"""The virtual plant's mechanics, without a bus: Physics(params, disturbance).advance().

The start, the end stops and gravity, belt slip and contact, the winding temperature.
Sign convention: tests/physicshelp.py.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import fields

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.plant.disturbance import Breathing, Disturbance, NoMotion
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.physics import Physics, PlantState

from .physicshelp import BARE_TISSUE, Recorder, _physics

FREE_AIR = {"surface_m": 10.0}  # the tissue is far beyond the travel: never touched
HORIZONTAL = {"probe_angle_deg": 90.0}  # gravity does not act along the rail


def _const(current: float) -> Callable[[PlantState], float]:
    return lambda s: current


# --- start, end stops, gravity -------------------------------------------------------------


def test_static_equilibrium_at_start_friction_holds_gravity() -> None:
    p = PlantParams()  # probe pointing down, default friction
    assert p.probe_angle_deg == 0.0 and p.gravity_n > 2.0
    ph = Physics(p)
    start = PlantState(**{f.name: getattr(ph.state, f.name) for f in fields(PlantState)})
    rec = Recorder(0.0)
    ph.advance(1.0, rec)
    s = ph.state
    assert rec.steps == 10_000  # 1 s in 0.1 ms substeps
    assert s.t == pytest.approx(1.0, abs=1e-9)
    assert s.x == pytest.approx(p.start_position_m, abs=1e-7)
    assert rec.x_max - rec.x_min < 1e-7
    assert s.v == 0.0 and s.omega == 0.0
    assert s.theta == pytest.approx(start.theta, abs=1e-9)
    # the belt carries the weight: its pull on the probe cancels gravity
    assert s.belt_n == pytest.approx(-p.gravity_n, abs=1e-6)
    assert s.contact_n == 0.0


@pytest.mark.parametrize("current", [5.0, 3.0])
def test_positive_current_drives_probe_to_far_end_stop(current: float) -> None:
    ph = _physics(**FREE_AIR)
    rec = Recorder(current)
    ph.advance(1.0, rec)
    travel = ph.p.travel_m
    assert ph.state.x == pytest.approx(travel, abs=5e-4)
    assert rec.x_max <= travel + 5e-4  # a fraction of a mm into the stop, no further
    assert ph.state.x > travel - 1e-4  # it got there
    assert ph.state.endstop_n < 0.0  # the stop pushes back


@pytest.mark.parametrize("current", [-5.0, -3.0])
def test_negative_current_drives_probe_to_retracted_end_stop(current: float) -> None:
    ph = _physics(**FREE_AIR)
    rec = Recorder(current)
    ph.advance(1.0, rec)
    assert ph.state.x == pytest.approx(0.0, abs=5e-4)
    assert rec.x_min >= -5e-4
    assert ph.state.x < 1e-4
    assert ph.state.endstop_n > 0.0


def test_without_friction_a_downward_probe_falls() -> None:
    ph = _physics(**FREE_AIR, gearbox_coulomb_n=0.0, rail_coulomb_n=0.0, probe_angle_deg=0.0)
    x0 = ph.state.x
    ph.advance(0.5, lambda s: 0.0)
    assert ph.state.x > x0 + 1e-3  # fell more than a millimetre toward the tissue
    assert ph.state.v > 0.0


def test_without_friction_a_horizontal_probe_stays() -> None:
    # no cogging either: a frictionless rotor would roll to a cogging detent
    # (tests/test_plant_effects.py); this test is about gravity and friction only
    ph = _physics(**FREE_AIR, gearbox_coulomb_n=0.0, rail_coulomb_n=0.0, cogging_torque_nm=0.0,
                  **HORIZONTAL)
    assert ph.p.gravity_n == pytest.approx(0.0, abs=1e-12)
    x0 = ph.state.x
    ph.advance(0.5, lambda s: 0.0)
    assert ph.state.x == pytest.approx(x0, abs=1e-9)
    assert abs(ph.state.v) < 1e-9


def test_upward_probe_falls_back_without_friction() -> None:
    ph = _physics(**FREE_AIR, gearbox_coulomb_n=0.0, rail_coulomb_n=0.0,
                  probe_angle_deg=180.0 - 1e-9, start_position_m=0.02)
    x0 = ph.state.x
    ph.advance(0.5, lambda s: 0.0)
    assert ph.state.x < x0 - 1e-3  # gravity now pulls toward the retracted end


# --- belt slip, contact ---------------------------------------------------------------------


def test_blocked_probe_belt_slips_above_its_limit() -> None:
    # tissue 1 mm beyond the probe, very stiff: the probe is blocked almost at once
    p = PlantParams(surface_m=0.003, tissue_stiffness=1e8, **BARE_TISSUE)
    current = 4.0
    assert current * p.force_per_amp > 2 * p.belt_slip_force_n  # ideal force ~39 N
    ph = Physics(p)
    slip0 = ph.state.slip_m
    rec = Recorder(current)
    ph.advance(0.3, rec)
    late = Recorder(current)
    ph.advance(0.2, late)
    # the spring part is clamped at the slip force; only belt damping may add a little
    assert rec.belt_abs_max <= p.belt_slip_force_n + 0.5
    assert rec.belt_abs_max > p.belt_slip_force_n - 0.5  # it did reach the limit
    assert ph.state.slip_m - slip0 > 1e-3  # the belt jumped teeth (millimetres of slip)
    # passive overload protection: once the impact is over, the tissue sees no more than
    # the slip force plus the probe's weight, however large the current
    assert late.contact_max <= p.belt_slip_force_n + p.gravity_n + 1.0
    assert late.belt_abs_max <= p.belt_slip_force_n + 0.5


def test_no_slip_below_the_limit() -> None:
    p = PlantParams(surface_m=0.003, tissue_stiffness=1e8, **BARE_TISSUE)
    ph = Physics(p)
    slip0 = ph.state.slip_m
    ph.advance(0.5, lambda s: 0.8)  # ~7.8 N ideal
    assert ph.state.slip_m == slip0


@pytest.mark.parametrize("current", [0.5, 1.0])
def test_quasi_static_contact_force(current: float) -> None:
    p = PlantParams(surface_m=0.005, tissue_stiffness=1e6, **BARE_TISSUE)
    ph = Physics(p)
    rec = Recorder(current)
    ph.advance(1.5, rec)
    ideal = current * p.force_per_amp + p.gravity_n
    f = ph.state.contact_n
    # the gear's friction grows with the force it transmits (planetary mesh loss)
    coulomb = p.gearbox_coulomb_n + p.rail_coulomb_n + p.gear_load_friction * (f - p.gravity_n)
    breakaway = p.stiction_ratio * coulomb
    assert p.force_per_amp == pytest.approx(
        p.gear_ratio * p.torque_constant_nm_per_a / p.pulley_radius_m)
    # pushed in, friction opposes the motion: ideal minus friction, inside the band
    assert ideal - breakaway - 0.3 <= f <= ideal - coulomb + 0.3
    # the belt drive's small-load stiffness is now k_b in series with the PLA frame
    assert ph.state.slip_m == pytest.approx(p.gravity_n / ph.belt_stiffness_n_per_m)
    # settled: the last 0.1 s changes it by little
    ph.advance(0.1, lambda s: current)
    assert abs(ph.state.contact_n - f) < 0.1


def test_contact_force_grows_with_current() -> None:
    forces = []
    for current in (0.6, 0.9, 1.2):
        ph = _physics(surface_m=0.005, tissue_stiffness=1e6, **BARE_TISSUE)
        ph.advance(1.0, _const(current))
        forces.append(ph.state.contact_n)
    slopes = [(b - a) / 0.3 for a, b in itertools.pairwise(forces)]
    fpa = PlantParams().force_per_amp
    for slope in slopes:
        assert slope == pytest.approx(fpa, rel=0.1)


def test_hunt_crossley_zero_when_not_touching() -> None:
    ph = _physics(surface_m=0.02, **BARE_TISSUE)
    for x in (-0.01, 0.0, 0.01, 0.0199999, 0.02):
        for v in (-1.0, 0.0, 1.0):
            f, surface = ph.contact_force(x, v, 0.0)
            assert f == 0.0
            assert surface == 0.02
    f, _ = ph.contact_force(0.021, 0.0, 0.0)
    expected = ph.p.tissue_stiffness * 0.001 ** ph.p.tissue_exponent
    assert f == pytest.approx(expected, rel=1e-9)
    # damping: pressing in increases it, retracting decreases it
    assert ph.contact_force(0.021, 0.1, 0.0)[0] > f > ph.contact_force(0.021, -0.1, 0.0)[0]


@settings(max_examples=300, deadline=None)
@given(
    x=st.floats(-0.1, 0.2, allow_nan=False),
    v=st.floats(-50.0, 50.0, allow_nan=False),
    t=st.floats(0.0, 100.0, allow_nan=False),
    breathing=st.booleans(),
)
def test_hunt_crossley_never_negative(x: float, v: float, t: float, breathing: bool) -> None:
    dist: Disturbance = Breathing() if breathing else NoMotion()
    ph = _physics(dist, **BARE_TISSUE)
    f, surface = ph.contact_force(x, v, t)
    assert math.isfinite(f)
    assert f >= 0.0
    assert surface == pytest.approx(ph.p.surface_m - dist(t))
    if x <= surface:
        assert f == 0.0


def test_fast_retraction_from_tissue_never_pulls() -> None:
    ph = _physics(surface_m=0.004)
    ph.advance(0.5, lambda s: 1.0)
    assert ph.state.contact_n > 1.0
    rec = Recorder(-11.0)
    ph.advance(0.2, rec)
    assert rec.contact_min >= 0.0
    assert ph.state.contact_n == 0.0


# --- thermal -------------------------------------------------------------------------------


def test_temperature_stays_at_ambient_without_current() -> None:
    for ambient in (25.0, 31.5):
        ph = _physics(**FREE_AIR, ambient_c=ambient)
        ph.advance(1.0, lambda s: 0.0)
        assert ph.state.winding_c == ambient
        assert ph.state.board_c == ambient


def test_temperature_rises_as_i_squared_r() -> None:
    cap_w = 1.0  # J/K: small, so 1 s gives a clear rise
    rises = {}
    for current in (2.0, 4.0):
        p = PlantParams(**FREE_AIR, winding_thermal_capacity_j_per_k=cap_w)
        ph = Physics(p)
        ph.advance(1.0, _const(current))
        rises[current] = (ph.state.winding_c - p.ambient_c, ph.state.board_c - p.ambient_c)
        # first-order thermal model: dT = P R_th (1 - exp(-t / (R_th C)))
        p_w = 1.5 * current ** 2 * p.phase_resistance_ohm
        tau = p.winding_thermal_resistance_k_per_w * cap_w
        expected_w = p_w * p.winding_thermal_resistance_k_per_w * (1 - math.exp(-1.0 / tau))
        assert rises[current][0] == pytest.approx(expected_w, rel=0.05)
        p_b = current ** 2 * p.board_loss_ohm
        tau_b = p.board_thermal_resistance_k_per_w * p.board_thermal_capacity_j_per_k
        expected_b = p_b * p.board_thermal_resistance_k_per_w * (1 - math.exp(-1.0 / tau_b))
        assert rises[current][1] == pytest.approx(expected_b, rel=0.05)
        assert rises[current][0] > 0 and rises[current][1] > 0
    # twice the current, four times the heating
    assert rises[4.0][0] / rises[2.0][0] == pytest.approx(4.0, rel=0.05)
    assert rises[4.0][1] / rises[2.0][1] == pytest.approx(4.0, rel=0.05)


def test_temperature_heats_with_negative_current_too() -> None:
    ph = _physics(**FREE_AIR, winding_thermal_capacity_j_per_k=1.0)
    ph.advance(0.5, lambda s: -3.0)
    assert ph.state.winding_c > ph.p.ambient_c + 0.1
