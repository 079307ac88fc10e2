"""Each physical effect of the re-founded plant (issue 13), against its own physics.

No bus, no wall clock: Physics, Tissue, Platform, Ft300Model and ArmRig directly.
"""

from __future__ import annotations

import itertools
import math
import random
import statistics
from collections.abc import Callable

import numpy as np
import pytest

from qdd_appliance.plant.arm import ArmRig
from qdd_appliance.plant.disturbance import Breathing, NoMotion
from qdd_appliance.plant.faults import FaultHooks
from qdd_appliance.plant.ft300 import Ft300Model
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.physics import Physics, PlantState
from qdd_appliance.plant.platform import Platform, platform_motor
from qdd_appliance.plant.tissue import PHANTOM, PORCINE, Tissue, with_tissue
from qdd_appliance.protocol.profiles import load_profile

STIFF_STOP = {"surface_m": 0.005, "start_position_m": 0.0049, "tissue_stiffness": 1e6,
              "tissue_stiffening_per_m": 0.0,
              "tissue_relax_fraction": 0.0, "platform_lead_m": 0.0, "probe_angle_deg": 90.0}


def _const(current: float) -> Callable[[PlantState], float]:
    return lambda s: current


def _release_current(load_a: float, **params: float) -> float:
    """Push on a stiff stop at ``load_a``, then ramp the current down: how far it must
    fall before the contact force drops by 0.1 N (the gear's friction band)."""
    ph = Physics(PlantParams(**{**STIFF_STOP, **params}))
    ph.advance(1.0, lambda s: load_a)
    f0 = ph.state.contact_n
    assert f0 > 3.0  # pressing on the stop
    i = load_a
    while ph.state.contact_n > f0 - 0.1 and i > -3.0:
        i -= 0.002
        ph.advance(0.004, _const(i))
    return load_a - i


def test_gear_friction_grows_with_the_transmitted_force() -> None:
    light, heavy = _release_current(0.8), _release_current(1.7)
    p = PlantParams()
    # the band is about 2 x friction; the heavy push carries ~8.7 N more through the gear,
    # which widens it by ~2 x 1.2 x 0.05 x 8.7 N, i.e. ~0.1 A: at least half of that
    extra_a = 2 * p.stiction_ratio * p.gear_load_friction * 0.9
    assert heavy - light > 0.5 * extra_a


def test_without_load_friction_the_band_does_not_grow() -> None:
    light = _release_current(0.8, gear_load_friction=0.0)
    heavy = _release_current(1.7, gear_load_friction=0.0)
    assert heavy == pytest.approx(light, abs=0.02)


def test_a_frictionless_rotor_settles_in_a_cogging_detent() -> None:
    p = PlantParams(surface_m=10.0, probe_angle_deg=90.0, gearbox_coulomb_n=0.0,
                    rail_coulomb_n=0.0, platform_lead_m=0.0)
    ph = Physics(p)
    ph.advance(1.0, lambda s: 0.0)
    phase = (p.cogging_periods_per_rev * ph.state.theta) % (2 * math.pi)
    assert min(phase, 2 * math.pi - phase) < 0.05  # sin = 0, the stable side
    assert ph.state.x != pytest.approx(p.start_position_m, abs=1e-7)  # it moved there


def test_torque_ripple_is_at_six_times_the_electrical_frequency() -> None:
    p = PlantParams()
    assert p.ripple_periods_per_rev == 6 * load_profile("ak60-6-servo").motor.pole_pairs


def test_the_belt_softens_when_the_slack_span_unloads() -> None:
    ph = Physics(PlantParams())
    p = ph.p
    k1 = ph.belt_stiffness_n_per_m
    assert k1 == p.belt_stiffness_n_per_m  # both spans: the paper's low-strain figure
    knee = 2 * p.tensioner_preload_n / k1
    below = (ph.belt_force(0.9 * knee) - ph.belt_force(0.5 * knee)) / (0.4 * knee)
    above = (ph.belt_force(1.4 * knee) - ph.belt_force(1.1 * knee)) / (0.3 * knee)
    assert below == pytest.approx(k1, rel=1e-9)
    assert above < 0.55 * below  # one span of the two
    assert ph.belt_force(-1.4 * knee) == pytest.approx(-ph.belt_force(1.4 * knee))


def test_porcine_tissue_stiffens_and_relaxes() -> None:
    t = Tissue(with_tissue(PlantParams(), "porcine"))
    n = PORCINE["tissue_exponent"]
    assert n > 1.0  # Hertz-like and beyond: stiffness grows with indentation
    assert t.stiffness(0.008) == pytest.approx(4 ** (n - 1) * t.stiffness(0.002), rel=1e-9)
    f0 = t.step(1e-3, 0.006, 0.0)  # a step indentation, then held
    for _ in range(10_000):  # 10 s
        f = t.step(1e-3, 0.006, 0.0)
    g = PORCINE["tissue_relax_fraction"]
    assert f0 == pytest.approx(t.elastic(0.006), rel=2e-3)  # one 1 ms step of relaxation
    assert f == pytest.approx((1 - g) * t.elastic(0.006), rel=0.01)


def test_the_phantom_is_stiffer_and_above_25_kpa() -> None:
    porcine = Tissue(with_tissue(PlantParams(), "porcine"))
    phantom = Tissue(with_tissue(PlantParams(), "phantom"))
    for depth in (0.001, 0.003, 0.005):
        relaxed_p = (1 - PORCINE["tissue_relax_fraction"]) * porcine.elastic(depth)
        relaxed_g = (1 - PHANTOM["tissue_relax_fraction"]) * phantom.elastic(depth)
        assert relaxed_g > relaxed_p
    # a 38 x 7 mm flat punch on a half-space: k = 2 E/(1 - nu^2) sqrt(A/pi), nu = 0.5
    k25 = 2 * 25e3 / 0.75 * math.sqrt(0.038 * 0.007 / math.pi)
    assert phantom.stiffness(0.002) > k25


def test_the_platform_shares_the_ak80_9_profile() -> None:
    assert platform_motor() == load_profile("ak80-9-servo").motor


def _tracking_error(contact_n: float) -> float:
    p = PlantParams()
    ref = Breathing()
    plat = Platform(p, ref(0.0))
    errors = []
    h = 1e-4
    for n in range(80_000):  # 8 s
        t = n * h
        plat.step(h, ref(t), contact_n)
        if t > 1.0:
            errors.append(ref(t) - plat.lift_m)
    return float(np.sqrt(np.mean(np.square(errors))))


def test_the_platform_lags_more_under_load() -> None:
    free, loaded = _tracking_error(0.0), _tracking_error(15.0)
    assert loaded > free
    assert free < 1e-3  # its own loop follows breathing within a millimetre


def test_the_platform_mount_sags_under_the_probe() -> None:
    p = PlantParams()
    plat = Platform(p, 0.0)
    for _ in range(20_000):
        plat.step(1e-4, 0.0, 10.0)
    assert plat.sag_m == pytest.approx(10.0 / p.platform_mount_stiffness_n_per_m, rel=0.02)


def test_ft300_static_noise_is_at_the_datasheet_level() -> None:
    p = PlantParams()
    ft = Ft300Model(p, FaultHooks(), random.Random(3))
    h, t = 1e-4, 0.0
    for _ in range(100_000):  # 10 s of a steady 5 N
        t += h
        ft.observe(h, 5.0)
        if ft.sample_due(t):
            ft.take(t, 5.0, 0.0)
    ft.release(t + 1.0)
    values = [s.force_n for s in ft.poll()]
    assert len(values) == pytest.approx(1000, abs=2)  # 100 Hz
    assert statistics.stdev(values) <= 0.1
    assert statistics.fmean(values) == pytest.approx(5.0, abs=0.02)


def test_ft300_low_pass_lags_a_step() -> None:
    p = PlantParams(ft_noise_n=0.0)
    ft = Ft300Model(p, FaultHooks(), random.Random(1))
    ft.observe(1e-4, 0.0)
    tau = 1 / (2 * math.pi * p.ft_filter_hz)
    for _ in range(round(tau / 1e-4)):
        ft.observe(1e-4, 1.0)
    assert ft.filtered_n == pytest.approx(1 - math.exp(-1), abs=0.02)


def _arm(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rig = ArmRig(PlantParams(), Breathing(start_s=2.0), target_n=5.0, seed=seed)
    r = rig.run(4.0, (2.0, 4.0))
    return r.true_force, r.ft_force


def test_arm_rig_is_deterministic_per_seed() -> None:
    a, b, c = _arm(1), _arm(1), _arm(2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[1], c[1])  # the FT300's noise differs


def test_arm_pid_holds_a_static_contact() -> None:
    rig = ArmRig(PlantParams(), NoMotion(), target_n=5.0, seed=1)
    r = rig.run(6.0, (4.0, 6.0))
    assert float(np.mean(r.true_force)) == pytest.approx(5.0, abs=0.3)


def test_the_ft300_flange_carries_the_body_on_its_pla_frame() -> None:
    # probe free in air: at rest the flange reads nothing (gravity tared); a current step
    # accelerates the carriage and the flange feels the reaction at once, ringing on the
    # frame's mode, long before any contact
    p = PlantParams(surface_m=10.0, probe_angle_deg=90.0, platform_lead_m=0.0,
                    start_position_m=0.026)
    ph = Physics(p)
    ph.advance(0.2, lambda s: 0.0)
    assert abs(ph.state.sensor_n) < 1e-6
    seen = []
    for _ in range(500):  # 50 ms
        ph.advance(1e-4, lambda s: 2.0)
        seen.append(ph.state.sensor_n)
    assert max(seen) > 0.5 and ph.state.contact_n == 0.0
    f_mode = math.sqrt(p.frame_stiffness_n_per_m / p.body_mass_kg) / (2 * math.pi)
    assert 20.0 < f_mode < 60.0  # the frame's mode sits below the FT300's 50 Hz filter


def test_a_rigid_frame_reads_contact_plus_carriage_inertia() -> None:
    p = PlantParams(frame_stiffness_n_per_m=0.0, surface_m=0.005, start_position_m=0.0049,
                    tissue_stiffness=1e6, platform_lead_m=0.0)
    ph = Physics(p)
    ph.advance(1.0, lambda s: 1.0)
    s = ph.state
    assert s.sensor_n == pytest.approx(s.contact_n + p.probe_mass_kg * s.accel, rel=1e-12)


def test_the_platform_speed_is_capped_by_its_back_emf() -> None:
    p = PlantParams()
    plat = Platform(p, 0.0)
    top = 0.0
    for _ in range(5000):  # a 50 mm step: the position loop asks for all it has
        plat.step(1e-4, 0.05, 0.0)
        top = max(top, plat.speed_m_s)
    motor = platform_motor()
    no_load = p.platform_supply_v * p.platform_kv_rpm_per_v / 60 / motor.gear_ratio
    assert top < no_load * p.platform_lead_m  # rev/s x lead
    assert top > 0.5 * no_load * p.platform_lead_m


# --- issue 13, redone: the belt's tooth jump, the FT300's USB latency timer ------------------


def _blocked_slip(current_a: float, **params: float) -> tuple[list[float], list[float]]:
    """A probe on a rigid stop driven past the belt's slip force: the slip offsets and the
    belt's spring force at every substep."""
    ph = Physics(PlantParams(**{**STIFF_STOP, "belt_damping_n_s_per_m": 0.0, **params}))
    slips: list[float] = []
    forces: list[float] = []

    def rec(s: PlantState) -> float:
        slips.append(s.slip_m)
        forces.append(s.belt_n)
        return current_a

    ph.advance(1.5, rec)
    return slips, forces


def test_a_belt_past_its_slip_force_jumps_whole_teeth() -> None:
    p = PlantParams()
    assert p.belt_tooth_pitch_m == 0.002  # GT2
    slips, forces = _blocked_slip(2.5)  # ~24 N of motor force against 15 N of grip
    jumps = [b - a for a, b in itertools.pairwise(slips) if b != a]
    assert len(jumps) >= 2
    for j in jumps:
        assert j / p.belt_tooth_pitch_m == pytest.approx(round(j / p.belt_tooth_pitch_m),
                                                          abs=1e-9)
    # each jump releases a tooth's worth of stretch: the force falls well below the slip force
    after = [forces[i + 1] for i in range(len(slips) - 1) if slips[i + 1] != slips[i]]
    k_one_span = p.belt_stiffness_n_per_m / 2
    for f in after:
        assert f < p.belt_slip_force_n - 0.8 * k_one_span * p.belt_tooth_pitch_m + 1.0


def test_a_plastic_belt_slip_holds_the_slip_force() -> None:
    p = PlantParams()
    slips, forces = _blocked_slip(2.5, belt_tooth_pitch_m=0.0)
    assert slips[-1] - slips[0] > 1e-3
    assert max(forces) == pytest.approx(p.belt_slip_force_n, abs=0.3)
    assert min(forces[len(forces) // 2:]) > p.belt_slip_force_n - 0.3  # no release


def _deliveries(timer_s: float) -> list[tuple[float, float]]:
    p = PlantParams(ft_noise_n=0.0, ft_usb_latency_timer_s=timer_s)
    ft = Ft300Model(p, FaultHooks(), random.Random(1))
    h, t = 1e-4, 0.0
    for _ in range(20_000):  # 2 s
        t += h
        ft.observe(h, 1.0)
        if ft.sample_due(t):
            ft.take(t, 1.0, 0.0)
    ft.release(10.0)
    return [(s.t_measured, s.t_available) for s in ft.poll()]


def test_the_usb_latency_timer_delivers_on_its_grid_and_bunches_samples() -> None:
    p = PlantParams()
    timer = 0.016  # ftdi_sio's default when low-latency mode is not set
    got = _deliveries(timer)
    assert len(got) == pytest.approx(200, abs=2)
    phase = got[0][1] % timer
    for measured, available in got:
        k = (available - phase) / timer
        assert k == pytest.approx(round(k), abs=1e-6)
        assert p.ft_latency_s - 1e-9 <= available - measured < p.ft_latency_s + timer + 1e-9
    per_packet: dict[float, int] = {}  # samples per USB packet
    for _, available in got:
        per_packet[round(available, 6)] = per_packet.get(round(available, 6), 0) + 1
    assert max(per_packet.values()) == 2  # 100 Hz into 62.5 flushes a second: some carry two
    late = [a - m for m, a in got]
    assert statistics.fmean(late) == pytest.approx(p.ft_latency_s + timer / 2, abs=0.002)


def test_without_the_latency_timer_each_sample_comes_after_its_frame() -> None:
    p = PlantParams()
    for measured, available in _deliveries(0.0):
        assert available - measured == pytest.approx(p.ft_latency_s, abs=1e-12)


def _first_samples(seed: int) -> tuple[float, float]:
    p = PlantParams(ft_usb_latency_timer_s=0.016)
    ft = Ft300Model(p, FaultHooks(), random.Random(seed))
    h, t = 1e-4, 0.0
    while not ft.sample_due(t):
        t += h
        ft.observe(h, 1.0)
    ft.take(t, 1.0, 0.0)
    return t, ft.available_at(t)


def test_the_ft300_clocks_start_at_their_own_phase_per_seed() -> None:
    runs = {seed: _first_samples(seed) for seed in range(1, 6)}
    assert runs[1] == _first_samples(1)  # deterministic for a seed
    firsts = {round(measured, 6) for measured, _ in runs.values()}
    assert len(firsts) >= 4  # the sensor's sampling phase differs between runs
    assert all(0.0 < m <= 0.0101 for m in firsts)  # within one 100 Hz period
    lates = {round(available - measured, 6) for measured, available in runs.values()}
    assert len(lates) >= 4  # and so does the adapter's timer against it


SOFT_STOP = {**STIFF_STOP, "tissue_stiffness": 5000.0, "tissue_exponent": 1.0,
             "gear_load_friction": 0.0}


def test_rail_friction_grows_with_the_contact_force() -> None:
    # the contact force is a moment on the rail carriage, so its friction grows with it:
    # pressing ~14.5 N (1.5 A on a soft stop, probe horizontal), the release band widens
    # by about 2 x stiction x mu x F / K_f = 2 x 1.2 x 0.2 x 1.5 A
    p = PlantParams(**SOFT_STOP)
    free = _release_current(1.5, **SOFT_STOP)
    loaded = _release_current(1.5, **{**SOFT_STOP, "rail_load_friction": 0.2})
    expected_a = 2 * p.stiction_ratio * 0.2 * 1.5
    assert loaded - free > 0.5 * expected_a
    assert loaded - free < 1.5 * expected_a
