"""The configuration's types: :class:`AppConfig` and its sections, frozen and typed.

Built and validated by :mod:`.sections` (one reader per TOML section) for :mod:`.app`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, get_args

from ..control.centring import CentringParams
from ..hardware.bus import BusConfig
from ..hardware.platform import PlatformSettings
from ..plant.params import PlantParams
from ..safety.limits import SafetyConfig
from .link import LinkConfig, LinkServiceConfig


@dataclass(frozen=True, slots=True)
class MotorConfig:
    profile: str = "ak60-6-servo"
    motor_id: int = 104


@dataclass(frozen=True, slots=True)
class GeometryConfig:
    """Nominal end-effector geometry (what the controller believes)."""

    pulley_radius_m: float = 0.04825
    travel_m: float = 0.052
    probe_mass_kg: float = 0.30
    probe_angle_deg: float = 0.0


@dataclass(frozen=True, slots=True)
class SimConfig:
    enabled: bool = False
    seed: int = 1
    params: PlantParams = field(default_factory=PlantParams)
    motion: str = "breathing"
    motion_start_s: float = 0.0
    motion_csv: str = ""
    tissue: str = "porcine"  # the tissue preset under [sim.plant]'s overrides


#: control.controller: the paper's PID as published, the guarded PID, the model-informed default
Controller = Literal["paper", "pid", "model"]
#: control.feedback: the estimate fused with the FT300, or the motor's own signals only
Feedback = Literal["fused", "sensorless"]
CONTROLLERS: tuple[Controller, ...] = get_args(Controller)
FEEDBACKS: tuple[Feedback, ...] = get_args(Feedback)


@dataclass(frozen=True, slots=True)
class ModelConfig:
    """The nominal model the estimator and controllers believe (never the plant's truth)."""

    motor_damping_nm_s_per_rad: float = 0.03  # paper: b_m = J_m / tau_mech
    gear_coulomb_n: float = 3.6  # from the 0.2 Nm backdrive torque (4.15 N at the pulley)
    rail_coulomb_n: float = 0.3
    friction_velocity_m_s: float = 0.002
    belt_stiffness_n_per_m: float = 2013.8  # paper
    belt_damping_n_s_per_m: float = 2.0  # assumption (not published)
    torque_constant_nm_per_a: float = 0.0  # this device's K_t (motor side); 0: the profile's
    # the running force-per-amp check against the FT300 (fused only; appliance/ktwatch.py):
    # past kt_warn_pct a warning, past kt_derate_pct (a stronger motor only) the identified
    # value applied, at most kt_derate_max_pct; past kt_trip_pct a trip (FT_DISAGREE)
    kt_check: bool = True
    kt_warn_pct: float = 5.0
    kt_derate_pct: float = 8.0
    kt_derate_max_pct: float = 20.0
    kt_trip_pct: float = 50.0  # an AK80-9 for the AK60-6 is +75 %; the fit swings to 25 %

    def kt(self, profile_kt: float) -> float:
        """The K_t the model believes: this device's measured one, else the profile's."""
        return self.torque_constant_nm_per_a or profile_kt


@dataclass(frozen=True, slots=True)
class ControlConfig:
    controller: Controller = "model"
    feedback: Feedback = "fused"
    rate_hz: float = 1000.0  # the rate to run at, if this host's control path fits it
    #: the slower rates the boot may choose instead, highest first (appliance/rate.py)
    fallback_rates_hz: tuple[float, ...] = (500.0, 250.0)
    force_n: float = 5.0
    kp: float | None = None  # None: the paper's gain schedule for force_n
    ki: float | None = None
    kd: float | None = None
    approach_speed_m_s: float = 0.010
    contact_threshold_n: float = 0.5
    max_current_a: float = 6.0  # what may push the probe at standstill
    #: beyond max_current_a, only as far as the motor damping takes it at the probe's speed
    transient_current_a: float = 10.0
    auto_arm: bool = False  # arm after the self-test without an operator (demo, bench)
    #: sensorless only: a sinusoidal current that keeps the gearbox sliding (control/dither.py)
    sensorless_dither_a: float = 3.0
    sensorless_dither_hz: float = 100.0


@dataclass(frozen=True, slots=True)
class Ft300Config:
    """The Robotiq FT 300 on a serial port (device only; the virtual plant has its own)."""

    enabled: bool = False
    port: str = "/dev/ttyUSB0"
    axis_sign: int = 1  # +1 or -1: which way the sensor's Fz points along the probe axis
    stall_after_s: float = 0.080  # no byte this long: the stream is stalled
    invalid_after_s: float = 0.160  # no good frame this long: the stream is invalid
    tare_on_start: bool = True  # zero the reading at start, before the probe touches


@dataclass(frozen=True, slots=True)
class EstopConfig:
    """A hardware emergency stop on a GPIO line (device only; hardware/estop.py)."""

    enabled: bool = False
    gpio: int = 17  # BCM number of the line the normally-closed contact pulls to ground


@dataclass(frozen=True, slots=True)
class PlatformConfig:
    """``[platform]``: the tissue platform's AK80-9 on the same bus (hardware/platform.py)."""

    enabled: bool = False
    motor_id: int = 105  # not the AK60-6's 104: the AK80-9 servo profile's default clashes
    profile: str = "ak80-9-servo"
    settings: PlatformSettings = field(default_factory=PlatformSettings)


@dataclass(frozen=True, slots=True)
class LinkSection:
    """``[link]``: the zenoh side (endpoints, profile, TLS) and the MAVLink side (ids,
    rates, timeouts, signing, the parameter store) of the remote link."""

    session: LinkConfig = field(default_factory=LinkConfig)
    service: LinkServiceConfig = field(default_factory=LinkServiceConfig)

    @property
    def enabled(self) -> bool:
        return self.session.enabled


@dataclass(frozen=True, slots=True)
class AppConfig:
    source: str = "<defaults>"
    bus: BusConfig = field(default_factory=BusConfig)
    motor: MotorConfig = field(default_factory=MotorConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    ft300: Ft300Config = field(default_factory=Ft300Config)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    link: LinkSection = field(default_factory=LinkSection)
    #: The overrides applied over the file, as ``origin: key=value`` (for logs and records).
    overrides: tuple[str, ...] = ()
    estop: EstopConfig = field(default_factory=EstopConfig)
    platform: PlatformConfig = field(default_factory=PlatformConfig)
    centring: CentringParams = field(default_factory=CentringParams)


#: The gains' upper bounds (the appliance's run-time GAIN_MAX: a typo must not make a
#: violent loop, from a file any more than from the link).
GAIN_BOUNDS = {"kp": 5.0, "ki": 200.0, "kd": 0.5}


__all__ = ["CONTROLLERS", "FEEDBACKS", "GAIN_BOUNDS", "AppConfig", "ControlConfig", "Controller",
           "EstopConfig", "Feedback", "Ft300Config", "GeometryConfig", "LinkSection", "ModelConfig",
           "MotorConfig", "PlatformConfig", "SimConfig"]
