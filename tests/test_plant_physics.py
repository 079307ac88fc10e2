"""The virtual plant's mechanics, without a bus: Physics(params, disturbance).advance().

Sign convention (qdd_appliance.plant.physics): x is the probe position along the rail,
0 = retracted, growing toward the tissue; positive current pushes the probe out;
gravity pulls along +x when the probe points down (probe_angle_deg = 0).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import astuple, fields
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.errors import ConfigError
from qdd_appliance.plant import fastloop
from qdd_appliance.plant.disturbance import (
    Breathing,
    CsvMotion,
    Disturbance,
    NoMotion,
    Sudden,
    make_disturbance,
)
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.physics import Physics, PlantState

FREE_AIR = {"surface_m": 10.0}  # the tissue is far beyond the travel: never touched
HORIZONTAL = {"probe_angle_deg": 90.0}  # gravity does not act along the rail
#: the bare Hunt-Crossley law (k d^n): no relaxing branch, the surface an ideal position
#: source; the QLV tissue and the platform have their own tests (test_plant_effects.py)
BARE_TISSUE = {"tissue_stiffening_per_m": 0.0, "tissue_relax_fraction": 0.0,
               "platform_lead_m": 0.0}


def _physics(disturbance: Disturbance | None = None, /, **overrides: float) -> Physics:
    return Physics(PlantParams(**overrides), disturbance)


def _const(current: float) -> Callable[[PlantState], float]:
    return lambda s: current


class Recorder:
    """A current reference that also records every substep's state."""

    def __init__(self, current: float | Callable[[PlantState], float]) -> None:
        self._current = current
        self.x_max = -math.inf
        self.x_min = math.inf
        self.belt_abs_max = 0.0
        self.contact_max = 0.0
        self.contact_min = math.inf
        self.all_finite = True
        self.steps = 0

    def __call__(self, s: PlantState) -> float:
        self.steps += 1
        self.x_max = max(self.x_max, s.x)
        self.x_min = min(self.x_min, s.x)
        self.belt_abs_max = max(self.belt_abs_max, abs(s.belt_n))
        self.contact_max = max(self.contact_max, s.contact_n)
        self.contact_min = min(self.contact_min, s.contact_n)
        if not all(math.isfinite(v) for v in astuple(s)):
            self.all_finite = False
        return self._current(s) if callable(self._current) else self._current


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


# --- disturbances --------------------------------------------------------------------------


def test_breathing_amplitude_and_period() -> None:
    b = Breathing()
    period = 60.0 / 14.6
    assert b.amplitude_m == pytest.approx(0.0099)
    samples = [b(i * period / 1000) for i in range(1001)]
    assert max(samples) == pytest.approx(0.0099, rel=1e-4)
    assert min(samples) == pytest.approx(-0.0099, rel=1e-4)
    assert b(period / 4) == pytest.approx(0.0099, rel=1e-9)
    assert b(period / 2) == pytest.approx(0.0, abs=1e-12)
    for t in (0.3, 1.1, 2.7):
        assert b(t + period) == pytest.approx(b(t), abs=1e-12)
        assert b(t + period / 2) == pytest.approx(-b(t), abs=1e-12)
    late = Breathing(start_s=3.0)
    assert late(2.99) == 0.0
    assert late(3.0 + period / 4) == pytest.approx(0.0099)


def test_sudden_movement_shape() -> None:
    start = 1.0
    s = Sudden(start_s=start)
    assert s(start) == 0.0
    assert s(start - 0.5) == 0.0
    assert s(start + 0.125) == pytest.approx(0.010)  # half way up at half the rise
    assert s(start + 0.25) == pytest.approx(0.020)  # peak at start + 0.25 s
    assert s(start + 0.375) == pytest.approx(0.010)
    assert s(start + 0.5) == pytest.approx(0.0, abs=1e-12)  # back at start + 0.5 s
    assert s(start + 0.7) == 0.0
    rise = [s(start + i * 0.25 / 100) for i in range(101)]
    assert all(b >= a for a, b in itertools.pairwise(rise))
    curve = [s(start + i * 0.5 / 1000) for i in range(1001)]
    assert max(curve) == pytest.approx(0.020, abs=1e-9)
    assert min(curve) >= 0.0


def test_disturbance_moves_the_surface_in_the_physics() -> None:
    dist = Sudden(start_s=0.1)
    ph = _physics(dist, surface_m=0.03, platform_lead_m=0.0)  # ideal source: exact surface
    ph.advance(0.35, lambda s: 0.0)  # t = 0.35 = peak
    assert ph.state.surface_m == pytest.approx(0.03 - 0.02, abs=1e-4)
    ph.advance(0.3, lambda s: 0.0)
    assert ph.state.surface_m == pytest.approx(0.03, abs=1e-9)


def test_moving_tissue_pushes_a_resting_probe() -> None:
    # the probe rests against the tissue; the surface then rises toward it by 20 mm
    ph = _physics(Sudden(start_s=0.2), surface_m=0.032, start_position_m=0.030,
                  tissue_stiffness=1e6, **BARE_TISSUE)
    ph.advance(0.2, lambda s: 0.3)
    x0 = ph.state.x
    rec = Recorder(0.3)
    ph.advance(0.25, rec)
    assert ph.state.x < x0 - 0.01  # pushed back by more than 10 mm
    assert rec.contact_max > 1.0


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "motion.csv"
    path.write_text(text)
    return path


def test_csv_motion_interpolates(tmp_path: Path) -> None:
    path = _write(tmp_path, "t_s,displacement_mm\n# a comment\n0,0\n\n1,10\n2,-4\n")
    m = CsvMotion(path)
    assert m(-1.0) == 0.0
    assert m(0.0) == 0.0
    assert m(0.5) == pytest.approx(0.005)
    assert m(1.0) == pytest.approx(0.010)
    assert m(1.25) == pytest.approx(0.0065)
    assert m(2.0) == pytest.approx(-0.004)
    assert m(99.0) == pytest.approx(-0.004)
    made = make_disturbance("csv", csv_path=str(path))
    assert made(0.5) == pytest.approx(0.005)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("t_s,displacement_mm\n0,0\nabc,1\n", 3, "expected"),
        ("0,0\n1,1\n2\n", 3, "expected"),
        ("0,0\n1,1\n1,2\n", 3, "increase"),
        ("0,0\n2,1\n1,2\n", 3, "increase"),
        ("0,0\n1,nan\n", 2, "finite"),
        ("0,0\n1,1\n2,1\ninf,3\n", 4, "finite"),
    ],
)
def test_csv_motion_bad_lines_name_the_line(tmp_path: Path, text: str, line: int,
                                            words: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        CsvMotion(path)
    assert f"line {line}:" in str(err.value)
    assert words in str(err.value)
    assert err.value.source == str(path)


def test_csv_motion_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="at least two rows"):
        CsvMotion(_write(tmp_path, "t_s,displacement_mm\n0,1\n"))
    with pytest.raises(ConfigError, match="cannot read"):
        CsvMotion(tmp_path / "missing.csv")
    with pytest.raises(ConfigError, match="csv path"):
        make_disturbance("csv")
    with pytest.raises(ConfigError, match="unknown motion"):
        make_disturbance("earthquake")


def test_make_disturbance_kinds() -> None:
    assert isinstance(make_disturbance("none"), NoMotion)
    assert make_disturbance("breathing") == Breathing()
    assert make_disturbance("sudden", start_s=1.5, amplitude_m=0.01) == Sudden(
        height_m=0.01, start_s=1.5)


# --- determinism, stability ------------------------------------------------------------------


def _scripted_run() -> PlantState:
    ph = _physics(Breathing(), surface_m=0.01)

    def ref(s: PlantState) -> float:  # a state-dependent "controller"
        return 1.5 + 2.0 * math.sin(40.0 * s.t) - 50.0 * s.v

    ph.advance(0.8, ref)
    return ph.state


def test_determinism_same_inputs_same_state() -> None:
    a, b = _scripted_run(), _scripted_run()
    assert a == b
    assert a.contact_n > 0.0  # the run did something worth comparing


def test_stability_six_amps_into_tissue() -> None:
    p = PlantParams()  # default tissue 18 mm beyond the start
    ph = Physics(p, Breathing())
    rec = Recorder(6.0)
    ph.advance(2.0, rec)
    assert rec.all_finite
    assert rec.steps == 20_000
    s = ph.state
    assert all(math.isfinite(v) for v in astuple(s))
    assert p.surface_m - 0.0099 < s.x < p.travel_m + 1e-3  # in the tissue, no blow-up
    assert rec.x_min > -1e-3 and rec.x_max < p.travel_m + 1e-3
    assert 0.0 < rec.contact_max < p.belt_slip_force_n + p.gravity_n + 5.0
    assert abs(s.v) < 1.0 and abs(s.omega) < 500.0
    assert s.winding_c < 60.0


# --- the fast loop (run_until) against the reference substep ---------------------------


class _HeldFirmware:
    """A firmware in current mode: what run_until needs of FirmwareEmulator."""

    def __init__(self, current: float) -> None:
        self.current = current
        self.velocity_out = 0.0
        self.last_command_t = 0.0
        self.speed_alpha = 0.05
        self.timeout_s = 0.0
        self.gear = 6.0

    def held_current(self) -> float | None:
        return self.current

    def current_ref(self, s: PlantState) -> float:  # the reference: what it does each substep
        self.velocity_out += (s.omega / self.gear - self.velocity_out) * self.speed_alpha
        return self.current


class _Lowpass:
    def __init__(self) -> None:
        self.filtered_n: float | None = None

    def filter_alpha(self, h: float) -> float:
        return 1.0 - math.exp(-2.0 * math.pi * 50.0 * h)

    def observe(self, h: float, force: float) -> None:
        self.filtered_n = force if self.filtered_n is None else (
            self.filtered_n + (force - self.filtered_n) * self.filter_alpha(h))


@pytest.mark.parametrize(("motion", "overrides", "held", "current"), [
    (Breathing(start_s=0.2), {"surface_m": 0.012}, True, 0.9),
    (Breathing(start_s=0.2), {"surface_m": 0.012}, False, 0.9),
    (Breathing(start_s=0.2), {"surface_m": 0.012, "rail_load_friction": 0.2}, True, 0.9),
    (Sudden(start_s=0.3), {"surface_m": 0.012, "platform_lead_m": 0.0}, True, 0.9),
    (Breathing(), {"surface_m": 0.012, "tissue_stiffening_per_m": 300.0,
                   "tissue_initial_stiffness_n_per_m": 400.0, "tissue_relax_fraction": 0.3,
                   "frame_stiffness_n_per_m": 0.0}, True, 0.9),
    # pressed into a stiff tissue past the belt's slip force: the tooth jumps
    (Breathing(), {"surface_m": 0.008, "tissue_stiffness": 1e6}, True, 2.5),
])
def test_fast_loop_is_the_reference_substep_bit_for_bit(
        motion: Disturbance, overrides: dict[str, float], held: bool, current: float) -> None:
    p = PlantParams(**overrides)
    ref, fast = Physics(p, motion), Physics(p, motion)
    fw_ref, fw_fast = _HeldFirmware(current), _HeldFirmware(current)
    lp_ref, lp_fast = _Lowpass(), _Lowpass()
    for _ in range(int(0.8 / p.substep_s)):
        ref.substep(p.substep_s, fw_ref.current_ref(ref.state))
        ref.state.board_c += 1e-4
        lp_ref.observe(p.substep_s, ref.state.sensor_n)
    t, event = 0.0, 0.0
    while t < 0.8 - 1e-9:  # in uneven chunks, with events, as the virtual plant calls it
        t = min(0.8, t + 0.00137)
        event += 0.0031
        fast.run_until(t, event, fw_fast.current_ref, lp_fast, 1e-4,
                       fw_fast if held else None)
    assert fast.state.t == ref.state.t
    assert astuple(fast.state) == astuple(ref.state)
    assert fast.state.contact_n > 0.05  # it touched the tissue
    assert (fw_fast.velocity_out, lp_fast.filtered_n) == (fw_ref.velocity_out, lp_ref.filtered_n)
    assert fast.tissue.relax_n == ref.tissue.relax_n
    if ref.platform is not None and fast.platform is not None:
        assert vars(fast.platform) == vars(ref.platform)
    if current > 2.0:
        assert fast.state.slip_m - p.gravity_n / p.belt_stiffness_n_per_m > p.belt_tooth_pitch_m


# --- the fast loop's pieces --------------------------------------------------------------------


@pytest.mark.parametrize("excess", [0.2, 0.5, -0.3, 5.0, 1e-6])
def test_the_stribeck_term_is_skipped_only_where_it_is_exactly_one(excess: float) -> None:
    # at and beyond the skip speed the Stribeck factor rounds to exactly 1, so skipping it
    # cannot change a bit; short of it (by a quarter) it must not
    x = fastloop.stribeck_skip(excess)
    for ratio in (x, x * 1.0001, x * 1.5, x * 10.0):
        assert 1.0 + excess * math.exp(-ratio ** 2) == 1.0
    assert 1.0 + excess * math.exp(-(0.75 * x) ** 2) != 1.0
    assert fastloop.stribeck_skip(0.0) == 0.0


def test_the_fast_loop_takes_up_state_the_reference_step_left() -> None:
    # the fast loop runs on copies of the platform's and the tissue's states: a reference
    # substep in between (a bench fixture's external force) must be picked up, so a run that
    # alternates the two equals one that takes only reference substeps
    p = PlantParams(surface_m=0.012)
    motion = Breathing(start_s=0.05)
    mixed, ref = Physics(p, motion), Physics(p, motion)
    fw_mixed, fw_ref = _HeldFirmware(0.9), _HeldFirmware(0.9)
    lp_mixed, lp_ref = _Lowpass(), _Lowpass()
    h = p.substep_s
    for k in range(1, 4001):
        if k % 7 == 0:  # now and then a reference substep, as with a fixture attached
            mixed.external = lambda s: 0.0
            mixed.run_until(k * h, k * h, fw_mixed.current_ref, lp_mixed)
            mixed.external = None
        else:
            mixed.run_until(k * h, k * h, fw_mixed.current_ref, lp_mixed, 0.0, fw_mixed)
        ref.substep(h, fw_ref.current_ref(ref.state))
        lp_ref.observe(h, ref.state.sensor_n)
    assert astuple(mixed.state) == astuple(ref.state)
    assert mixed.state.contact_n > 0.05
    assert mixed.tissue.relax_n == ref.tissue.relax_n
    assert mixed.platform is not None and ref.platform is not None
    assert vars(mixed.platform) == vars(ref.platform)
