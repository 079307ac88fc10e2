"""Bench characterisation of the plant, measured through the bus like real hardware.

Four experiments, each in lockstep on a fresh plant in the bench pose (probe
horizontal, so gravity does not bias the rail), driven over CAN by the real
driver and read from the status frames and the FT300 model:

* backdrive force: zero current, a force gauge pushes the probe out then pulls it
  back at a slow constant speed; the mean of the two steady gauge readings;
* static force per amp: probe blocked on a rigid stop, a preload, then currents
  stepped up; the slope of FT300 force against current (on a monotone sweep the
  gearbox always sticks the same way, so friction is an offset and leaves the
  slope: :mod:`qdd_appliance.forceperamp`, which ``qdd calibrate force-per-amp``
  runs on a device);
* belt-mode natural frequency: probe free, a stepped-sine current; the peak of the
  FT300's response (it sees the probe's inertial reaction) per amp;
* sliding friction: probe free, constant currents out and back; the encoder's
  steady speed at each, fitted for Coulomb friction, damping and a constant bias
  (:mod:`qdd_appliance.friction`, the same procedure ``qdd calibrate friction``
  runs on a device). This one needs only the motor: it is what sets ``[model]
  gear_coulomb_n``, the friction the sensorless estimator believes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..app.rig import lockstep_rig
from ..config.app import AppConfig
from ..plant.params import PlantParams
from ..plant.physics import PlantState
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile
from .forceperamp import ForcePerAmpFit, StepPlan, fit_force_per_amp, run_steps
from .forceperamp import check_plan as check_steps
from .friction import FrictionFit, SweepPlan, check_plan, fit_friction, run_sweep

PUSH_SPEED_M_S = 0.0005  # "pushed slowly": 0.5 mm/s
GAUGE_STIFFNESS = 5000.0  # N/m, a bench force gauge
RATE_HZ = 1000.0
#: N K_t / r of the AK60-6 on the paper's pulley: the plans' currents are sized for it
AK60_6_FORCE_PER_AMP = 6.0 * 0.078 / 0.04825
#: A rigid stop 0.5 mm ahead of the probe (for the force per amp): stiff, linear, dead.
RIGID_STOP = {"surface_m": 0.030, "tissue_exponent": 1.0, "tissue_stiffness": 2.0e5,
              "tissue_damping_s_per_m": 0.01, "tissue_stiffening_per_m": 0.0,
              "tissue_relax_fraction": 0.0, "platform_lead_m": 0.0}  # a block on the bench


class _Bench:
    """One plant + one driver on a private virtual bus, stepped in lockstep."""

    def __init__(self, profile: FirmwareProfile, motor_id: int, params: PlantParams,
                 seed: int) -> None:
        self._rig = lockstep_rig(profile, motor_id, lambda bus: VirtualPlant(
            bus, profile, motor_id=motor_id, params=params, seed=seed), prefix="bench")
        self.clock, self.plant, self.motor = self._rig.clock, self._rig.plant, self._rig.motor
        self.forces: list[tuple[float, float]] = []

    def run(self, seconds: float, current: Callable[[float], float]) -> None:
        dt = 1.0 / RATE_HZ
        for _ in range(round(seconds * RATE_HZ)):
            self.motor.poll()
            self.motor.command_current(current(self.clock.now()))
            self.clock.advance(dt)
            for s in self.plant.ft300.poll():
                self.forces.append((s.t_measured, s.force_n))

    def close(self) -> None:
        self.motor.safe_zero()
        self._rig.close()


def force_per_amp_nominal(cfg: AppConfig, profile: FirmwareProfile) -> float:
    """N K_t / r: the nominal force per amp at the probe, as the estimator believes it."""
    kt = cfg.model.kt(profile.motor.torque_constant_nm_per_a)  # wiring.nominal_model's
    return profile.motor.gear_ratio * kt / cfg.geometry.pulley_radius_m


def _bench_params(cfg: AppConfig, **changes: Any) -> PlantParams:
    base = cfg.sim.params
    return replace(base, **{"probe_angle_deg": 90.0, "surface_m": 10.0, **changes})


def backdrive_force(cfg: AppConfig, profile: FirmwareProfile) -> dict[str, float]:
    p = _bench_params(cfg, start_position_m=0.010)
    bench = _Bench(profile, cfg.motor.motor_id, p, cfg.sim.seed)
    gauge: dict[str, float] = {}
    travel, v = 0.016, PUSH_SPEED_M_S
    t_out = travel / v

    def anchor(t: float) -> float:
        return 0.010 + (v * t if t < t_out else v * (2 * t_out - t))

    def fixture(s: PlantState) -> float:
        f = GAUGE_STIFFNESS * (anchor(s.t) - s.x)
        gauge["f"] = f
        return f

    bench.plant.physics.external = fixture
    samples: dict[str, list[float]] = {"out": [], "in": []}
    dt = 1.0 / RATE_HZ
    try:
        for k in range(int(2 * t_out * RATE_HZ)):
            t = k * dt
            bench.motor.poll()
            bench.motor.command_current(0.0)
            bench.clock.advance(dt)
            if 0.3 * t_out < t < 0.9 * t_out:
                samples["out"].append(gauge["f"])
            elif 1.3 * t_out < t < 1.9 * t_out:
                samples["in"].append(gauge["f"])
    finally:
        bench.close()
    f_out = float(np.mean(samples["out"]))
    f_in = float(-np.mean(samples["in"]))
    return {"backdrive_force_n": (f_out + f_in) / 2, "backdrive_out_n": f_out,
            "backdrive_in_n": f_in, "push_speed_mm_s": v * 1000}


def force_per_amp(cfg: AppConfig, profile: FirmwareProfile) -> dict[str, float]:
    """The probe on a rigid stop, the current stepped up (:mod:`qdd_appliance.forceperamp`,
    the procedure ``qdd calibrate force-per-amp`` runs on a device), in lockstep."""
    p = _bench_params(cfg, **RIGID_STOP, start_position_m=0.0295)
    bench = _Bench(profile, cfg.motor.motor_id, p, cfg.sim.seed)
    plan, kf = step_plan(cfg, profile), force_per_amp_nominal(cfg, profile)
    check_steps(plan, force_per_amp_n=kf, force_limit_n=cfg.safety.force_limit_n)
    try:
        steps = run_steps(bench.motor, bench.plant.ft300, bench.clock, plan,
                          radius_m=cfg.geometry.pulley_radius_m,
                          force_limit_n=cfg.safety.force_limit_n, force_per_amp_n=kf,
                          belt_stiffness_n_per_m=cfg.model.belt_stiffness_n_per_m)
    finally:
        bench.close()
    return force_per_amp_report(cfg, profile, fit_force_per_amp(steps))


def force_per_amp_report(cfg: AppConfig, profile: FirmwareProfile,
                         fit: ForcePerAmpFit) -> dict[str, float]:
    """The fit against the model's N K_t / r, and the K_t it implies."""
    ideal = force_per_amp_nominal(cfg, profile)
    amps, force, _ = fit.steps[-1]
    slope = fit.force_per_amp_n_per_a
    return {"force_per_amp_n_per_a": slope, "friction_offset_n": -fit.offset_n,
            "raw_force_per_amp_at_max_n_per_a": force / amps,
            "ideal_n_kt_over_r": ideal, "force_per_amp_error_pct": 100 * (slope / ideal - 1),
            "force_per_amp_residual_rms_n": fit.residual_rms_n,
            "torque_constant_nm_per_a": slope * cfg.geometry.pulley_radius_m
            / profile.motor.gear_ratio}


def belt_mode(cfg: AppConfig, profile: FirmwareProfile) -> dict[str, float]:
    p = _bench_params(cfg, start_position_m=0.026)
    freqs = np.arange(4.0, 30.5, 1.0)
    amps = 3.0  # large enough that the belt force beats the rail's stiction
    dwell, settle = 1.2, 0.5
    gains = []
    for f in freqs:
        bench = _Bench(profile, cfg.motor.motor_id, p, cfg.sim.seed)
        w = 2 * math.pi * float(f)

        def drive(t: float, w: float = w) -> float:
            return amps * math.sin(w * t)

        try:
            bench.run(dwell, drive)
        finally:
            bench.close()
        data = [(t, v) for t, v in bench.forces if settle <= t < dwell and math.isfinite(v)]
        t_arr, f_arr = np.array(data).T
        basis = np.column_stack([np.sin(2 * np.pi * f * t_arr), np.cos(2 * np.pi * f * t_arr),
                                 np.ones_like(t_arr)])
        coef = np.linalg.lstsq(basis, f_arr, rcond=None)[0]
        gains.append(float(np.hypot(coef[0], coef[1])) / amps)
    k = int(np.argmax(gains))
    peak = float(freqs[k])
    if 0 < k < len(gains) - 1:  # parabolic refinement on the 1 Hz grid
        a, b, c = gains[k - 1], gains[k], gains[k + 1]
        denom = a - 2 * b + c
        if denom != 0:
            peak += 0.5 * (a - c) / denom
    return {"belt_mode_hz": peak, "belt_mode_peak_gain_n_per_a": gains[k],
            "belt_mode_model_hz": math.sqrt(p.belt_stiffness_n_per_m / p.probe_mass_kg) / (
                2 * math.pi)}


def level_scale(cfg: AppConfig, profile: FirmwareProfile) -> float:
    """The plans' currents are the AK60-6's; this factor gives the same forces at the probe
    on the configured motor (an AK80-9 has 2.2 times the force per amp)."""
    return AK60_6_FORCE_PER_AMP / force_per_amp_nominal(cfg, profile)


def sweep_plan(cfg: AppConfig, profile: FirmwareProfile, rate_hz: float = RATE_HZ
               ) -> SweepPlan:
    """The friction sweep's plan for this configuration: the forces of the AK60-6's
    levels, its soft travel limits, and a speed bound of 80 % of the velocity
    interlock's."""
    s = cfg.safety
    return SweepPlan(rate_hz=rate_hz, travel_min_m=s.travel_min_m, travel_max_m=s.travel_max_m,
                     speed_limit_m_s=0.8 * s.velocity_limit_m_s).scaled(
        level_scale(cfg, profile))


def step_plan(cfg: AppConfig, profile: FirmwareProfile, rate_hz: float = RATE_HZ) -> StepPlan:
    """The force-per-amp steps for this configuration: the AK60-6's forces."""
    return StepPlan(rate_hz=rate_hz).scaled(level_scale(cfg, profile))


def friction_report(cfg: AppConfig, profile: FirmwareProfile,
                    fit: FrictionFit) -> dict[str, float | int]:
    """The fit in the config's terms: the gearbox's share, and the nominal damping."""
    n_over_r = profile.motor.gear_ratio / cfg.geometry.pulley_radius_m
    nominal_damping = cfg.model.motor_damping_nm_s_per_rad * n_over_r ** 2
    return {"friction_coulomb_n": fit.coulomb_n,
            "friction_damping_n_s_per_m": fit.damping_n_s_per_m,
            "friction_damping_nominal_n_s_per_m": float(nominal_damping),
            "friction_bias_n": fit.bias_n,
            "friction_residual_rms_n": fit.residual_rms_n,
            "friction_segments_used": fit.segments_used,
            "gear_coulomb_n": fit.coulomb_n - cfg.model.rail_coulomb_n,
            # the model puts all viscous damping on the motor shaft: the same, in its units
            "motor_damping_nm_s_per_rad": fit.damping_n_s_per_m / n_over_r ** 2}


def friction_sweep(cfg: AppConfig, profile: FirmwareProfile) -> dict[str, float | int]:
    """Sliding friction and damping at the probe, from current and encoder only
    (:mod:`qdd_appliance.friction`), on the bench plant in lockstep."""
    bench = _Bench(profile, cfg.motor.motor_id, _bench_params(cfg, start_position_m=0.015),
                   cfg.sim.seed)
    plan = sweep_plan(cfg, profile)
    kf = force_per_amp_nominal(cfg, profile)
    check_plan(plan, force_per_amp_n=kf, force_limit_n=cfg.safety.force_limit_n)
    try:
        segments = run_sweep(bench.motor, bench.clock, plan,
                             radius_m=cfg.geometry.pulley_radius_m)
    finally:
        bench.close()
    return friction_report(cfg, profile, fit_friction(segments, plan, force_per_amp_n=kf))


def characterize(cfg: AppConfig, profile: FirmwareProfile) -> dict[str, Any]:
    out: dict[str, Any] = {"profile": profile.name}
    out.update(backdrive_force(cfg, profile))
    out.update(force_per_amp(cfg, profile))
    out.update(belt_mode(cfg, profile))
    out.update(friction_sweep(cfg, profile))
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}
