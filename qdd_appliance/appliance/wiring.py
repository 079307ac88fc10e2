"""Building the estimator and controller from configuration and the firmware profile."""

from __future__ import annotations

from ..config.app import AppConfig
from ..control.base import ForceController
from ..control.model_informed import DEFAULT_GAINS as MODEL_GAINS
from ..control.model_informed import ModelInformed
from ..control.paper import PaperPid, paper_gains
from ..control.pid import ForcePid, PidGains
from ..estimation.kalman import ForceEstimator
from ..estimation.model import NominalModel
from ..protocol.profiles import FirmwareProfile
from ..safety.interlocks import Interlocks


def nominal_model(cfg: AppConfig, profile: FirmwareProfile) -> NominalModel:
    m, g, mo = profile.motor, cfg.geometry, cfg.model
    n_over_r = m.gear_ratio / g.pulley_radius_m
    return NominalModel(
        force_per_amp=mo.kt(m.torque_constant_nm_per_a) * n_over_r,
        reflected_mass_kg=m.rotor_inertia_kg_m2 * n_over_r ** 2,
        damping_n_s_per_m=mo.motor_damping_nm_s_per_rad * n_over_r ** 2,
        gear_coulomb_n=mo.gear_coulomb_n,
        rail_coulomb_n=mo.rail_coulomb_n,
        friction_velocity_m_s=mo.friction_velocity_m_s,
        probe_mass_kg=g.probe_mass_kg,
        probe_angle_deg=g.probe_angle_deg,
        pulley_radius_m=g.pulley_radius_m,
    )


def build_estimator(cfg: AppConfig, model: NominalModel, profile: FirmwareProfile
                    ) -> ForceEstimator:
    return ForceEstimator(model, belt_stiffness_n_per_m=cfg.model.belt_stiffness_n_per_m,
                          belt_damping_n_s_per_m=cfg.model.belt_damping_n_s_per_m,
                          current_tau_s=profile.motor.current_loop_tau_s,
                          speed_filter_tau_s=profile.status.speed_filter_tau_s,
                          fused=cfg.control.feedback == "fused")


def fused_feedback(cfg: AppConfig) -> bool:
    """Whether the loop watches the FT300 (the paper's controller always does)."""
    return cfg.control.feedback == "fused" or cfg.control.controller == "paper"


def build_interlocks(cfg: AppConfig, model: NominalModel, profile: FirmwareProfile
                     ) -> Interlocks:
    return Interlocks(cfg.safety, rate_hz=cfg.control.rate_hz, fused=fused_feedback(cfg),
                      moving_mass_kg=model.probe_mass_kg + model.reflected_mass_kg,
                      force_per_amp=model.force_per_amp,
                      damping_n_s_per_m=model.damping_n_s_per_m,
                      error_name=dict(profile.error_codes),
                      rated_current_a=profile.motor.rated_current_a,
                      peak_current_a=profile.motor.peak_current_a)


def _gains(cfg: AppConfig, default: PidGains) -> PidGains:
    c = cfg.control
    return PidGains(default.kp if c.kp is None else c.kp, default.ki if c.ki is None else c.ki,
                    default.kd if c.kd is None else c.kd)


#: The model-informed feed-forward never asks for more than this share of the speed limit.
FEEDFORWARD_SPEED_SHARE = 0.8


def build_controller(cfg: AppConfig, model: NominalModel, *, sudden: bool = False
                     ) -> ForceController:
    c = cfg.control
    own = c.kp is not None or c.ki is not None or c.kd is not None  # the operator's gains
    if c.controller == "paper":  # as published: a plain clamp at the current limit
        pid = PaperPid.for_target(c.force_n, c.max_current_a, sudden=sudden)
        if own:
            g = _gains(cfg, PidGains(pid.kp, pid.ki, pid.kd))
            pid = PaperPid(g.kp, g.ki, g.kd, c.max_current_a)
        return pid
    # the appliance's controllers may ask up to the transient limit; the interlocks allow
    # beyond max_current_a only what the motor's damping takes at the probe's speed
    limit = max(c.max_current_a, c.transient_current_a)
    if c.controller == "pid":
        kp, ki, kd = paper_gains(c.force_n)  # the published schedule, with our PID's guards
        feedback = "sensor" if c.feedback == "fused" else "estimate"
        return ForcePid(_gains(cfg, PidGains(kp, ki, kd)), limit, feedback=feedback)
    ctl = ModelInformed.default(model, limit, c.force_n, _gains(cfg, MODEL_GAINS) if own else None)
    ctl.surface_speed_cap_m_s = FEEDFORWARD_SPEED_SHARE * cfg.safety.velocity_limit_m_s
    return ctl
