"""The virtual plant's determinism and stability, and the fast loop (run_until,
qdd_appliance.plant.fastloop) held bit for bit to the reference substep.
"""

from __future__ import annotations

import math
from dataclasses import astuple

import pytest

from qdd_appliance.plant import fastloop
from qdd_appliance.plant.disturbance import Breathing, Disturbance, NoMotion, Sudden
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.physics import Physics, PlantState

from .physicshelp import Recorder, _physics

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
    # on the platform (the compiled loop, fastkernel.py): a disturbance evaluated in
    # Python (sudden), and no motion (inlined)
    (Sudden(start_s=0.3), {"surface_m": 0.012}, True, 0.9),
    (NoMotion(), {"surface_m": 0.012}, True, 0.9),
    (Breathing(), {"surface_m": 0.012, "tissue_stiffening_per_m": 300.0,
                   "tissue_initial_stiffness_n_per_m": 400.0, "tissue_relax_fraction": 0.3,
                   "frame_stiffness_n_per_m": 0.0}, True, 0.9),
    # pressed into a stiff tissue past the belt's slip force: the tooth jumps
    (Breathing(), {"surface_m": 0.008, "tissue_stiffness": 1e6}, True, 2.5),
    # the centring arm's offset of the base and its speed (centringarm.py), either source
    (Breathing(start_s=0.2), {"surface_m": 0.016, "base_offset_m": 0.004,
                              "base_speed_m_s": 0.003}, True, 0.9),
    (Sudden(start_s=0.3), {"surface_m": 0.016, "platform_lead_m": 0.0, "base_offset_m": 0.004,
                           "base_speed_m_s": -0.003}, False, 0.9),
])
def test_fast_loop_is_the_reference_substep_bit_for_bit(
        motion: Disturbance, overrides: dict[str, float], held: bool, current: float) -> None:
    arm = {k: overrides[k] for k in ("base_offset_m", "base_speed_m_s") if k in overrides}
    p = PlantParams(**{k: v for k, v in overrides.items() if k not in arm})
    ref, fast = Physics(p, motion), Physics(p, motion)
    for ph in (ref, fast):
        ph.base_offset_m = arm.get("base_offset_m", 0.0)
        ph.base_speed_m_s = arm.get("base_speed_m_s", 0.0)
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


def test_the_compiled_loop_runs_the_common_case_and_leaves_the_rest_to_python() -> None:
    # the tissue on the platform, the firmware holding its current: the compiled loop
    # (fastkernel.py) takes the substeps, so the bit-for-bit test above holds it too (a
    # disturbance it does not inline is evaluated first); no platform keeps the Python loop
    p = PlantParams(surface_m=0.012)
    for motion, inlined in ((Breathing(start_s=0.05), True), (NoMotion(), True),
                            (Sudden(start_s=0.001), False)):
        ph, fw = Physics(p, motion), _HeldFirmware(0.9)
        assert ph.run_until(0.01, 0.01, fw.current_ref, _Lowpass(), 0.0, fw) == 100
        assert ph.fast_parts is not None and ph.fast_parts.compiled is not None
        assert (ph.fast_parts.compiled.reference is None) == inlined
    ideal = Physics(PlantParams(surface_m=0.012, platform_lead_m=0.0), Breathing())
    fw = _HeldFirmware(0.9)
    assert ideal.run_until(0.01, 0.01, fw.current_ref, None, 0.0, fw) == 100
    assert ideal.fast_parts is not None and ideal.fast_parts.compiled is None
