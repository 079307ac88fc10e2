"""One reader per TOML section, each collecting its problems (never stopping at the
first), and the cross-checks between sections: :func:`collect` builds an AppConfig."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import fields
from typing import Any, TypeVar, cast

from ..control.centring import CentringParams, parse_problems
from ..control.dither import MIN_SAMPLES_PER_PERIOD
from ..errors import ConfigError
from ..hardware.bus import ALLOWED_INTERFACES, BusConfig
from ..plant.disturbance import MOTIONS
from ..plant.params import PlantParams, parse_plant_params
from ..plant.tissue import TISSUES, with_tissue
from ..protocol.profiles import load_profile
from ..safety.limits import SafetyConfig, parse_safety
from .layered import LayeredTable, Override, Problems, apply_overrides
from .link import DEFAULT_LISTEN, LinkConfig, LinkServiceConfig, exposure_problems
from .platform import check_platform, read_platform
from .schema import (
    CONTROLLERS,
    FEEDBACKS,
    GAIN_BOUNDS,
    AppConfig,
    ControlConfig,
    Controller,
    EstopConfig,
    Feedback,
    Ft300Config,
    GeometryConfig,
    LinkSection,
    ModelConfig,
    MotorConfig,
    SimConfig,
)
from .tomlread import Table


def collect(data: Mapping[str, Any], *, source: str, overrides: Sequence[Override],
             errors: Sequence[ConfigError] = ()) -> tuple[AppConfig, list[ConfigError]]:
    problems = Problems()
    for exc in errors:
        problems.add(exc)
    root = LayeredTable(apply_overrides(data, overrides, problems), source=source,
                        problems=problems)
    bus = _bus(root.table("bus", optional=True))
    motor = _motor(root.table("motor", optional=True))
    geometry = _geometry(root.table("geometry", optional=True))
    sim = _sim(root.table("sim", optional=True))
    control = _control(root.table("control", optional=True))
    model = _model(root.table("model", optional=True))
    ft300 = _ft300(root.table("ft300", optional=True))
    safety = parse_safety(root.table("safety", optional=True), travel_m=geometry.travel_m)
    link = _link(root.table("link", optional=True))
    estop = _estop(root.table("estop", optional=True))
    platform_table = root.table("platform", optional=True)
    platform = read_platform(platform_table)
    check_platform(platform_table, platform, motor)
    centring = _centring(root.table("centring", optional=True))
    root.done()
    _cross_check(root, bus, motor, sim, control, ft300, safety)
    applied = tuple(f"{o.origin}: {o.key}={o.text}" for o in overrides)
    cfg = AppConfig(source, bus, motor, geometry, sim, control, model, ft300, safety, link,
                    applied, estop, platform, centring)
    return cfg, list(problems.items)


def _bus(t: LayeredTable) -> BusConfig:
    d = BusConfig()
    bus = BusConfig(
        interface=t.string("interface", d.interface, choices=ALLOWED_INTERFACES),
        channel=t.string("channel", d.channel),
        bitrate=t.integer("bitrate", d.bitrate, min=10_000, max=1_000_000),
    )
    t.done()
    return bus


def _motor(t: LayeredTable) -> MotorConfig:
    d = MotorConfig()
    motor = MotorConfig(profile=t.string("profile", d.profile),
                        motor_id=t.integer("id", d.motor_id, min=0, max=255))
    t.done()
    return motor


def _geometry(t: LayeredTable) -> GeometryConfig:
    g = GeometryConfig()
    geometry = GeometryConfig(
        pulley_radius_m=t.number("pulley_radius_m", g.pulley_radius_m, positive=True, max=1.0),
        travel_m=t.number("travel_m", g.travel_m, positive=True, max=g.travel_m),
        probe_mass_kg=t.number("probe_mass_kg", g.probe_mass_kg, positive=True, max=10.0),
        probe_angle_deg=t.number("probe_angle_deg", g.probe_angle_deg, min=-90.0, max=90.0),
    )
    t.done()
    return geometry


def _sim(t: LayeredTable) -> SimConfig:
    d = SimConfig()
    enabled = t.boolean("enabled", d.enabled)
    seed = t.integer("seed", d.seed, min=0)
    motion = t.string("motion", d.motion, choices=MOTIONS)
    motion_start = t.number("motion_start_s", d.motion_start_s, min=0.0)
    motion_csv = t.string("motion_csv", d.motion_csv)
    tissue = t.string("tissue", d.tissue, choices=tuple(TISSUES))
    base = with_tissue(PlantParams(), tissue if tissue in TISSUES else d.tissue)
    params = _plant_params(t.table("plant", optional=True), base)
    t.done()
    if motion == "csv" and not motion_csv and not t.problems.any_of("sim.motion"):
        t.report("motion_csv", "motion = 'csv' needs motion_csv")
    return SimConfig(enabled, seed, params, motion, motion_start, motion_csv, tissue)


def _plant_params(t: LayeredTable, base: PlantParams) -> PlantParams:
    before = len(t.problems)
    try:
        return parse_plant_params(t, base)
    except ConfigError as exc:  # a cross-check; moot if one of its values was already wrong
        if len(t.problems) == before:
            t.problems.add(exc)
        return base


def _control(t: LayeredTable) -> ControlConfig:
    c = ControlConfig()
    control = ControlConfig(
        controller=cast(Controller, t.string("controller", c.controller, choices=CONTROLLERS)),
        feedback=cast(Feedback, t.string("feedback", c.feedback, choices=FEEDBACKS)),
        rate_hz=t.number("rate_hz", c.rate_hz, min=10.0, max=2000.0),
        fallback_rates_hz=_rates(t, "fallback_rates_hz", c.fallback_rates_hz),
        force_n=t.number("force_n", c.force_n, min=0.0),
        kp=_optional(t, "kp"), ki=_optional(t, "ki"), kd=_optional(t, "kd"),
        approach_speed_m_s=t.number("approach_speed_m_s", c.approach_speed_m_s,
                                    positive=True, max=0.05),
        contact_threshold_n=t.number("contact_threshold_n", c.contact_threshold_n,
                                     positive=True, max=5.0),
        max_current_a=t.number("max_current_a", c.max_current_a, positive=True),
        transient_current_a=t.number("transient_current_a", c.transient_current_a,
                                     positive=True),
        auto_arm=t.boolean("auto_arm", c.auto_arm),
        sensorless_dither_a=t.number("sensorless_dither_a", c.sensorless_dither_a,
                                     min=0.0, max=5.0),
        sensorless_dither_hz=t.number("sensorless_dither_hz", c.sensorless_dither_hz,
                                      min=10.0, max=500.0),
    )
    if (control.feedback == "sensorless" and control.sensorless_dither_a > 0
            and control.rate_hz < MIN_SAMPLES_PER_PERIOD * control.sensorless_dither_hz
            and not t.problems.any_of("control.rate_hz", "control.sensorless_dither_hz")):
        t.report("sensorless_dither_hz",
                 f"{control.sensorless_dither_hz:g} Hz needs control.rate_hz of at least "
                 f"{MIN_SAMPLES_PER_PERIOD * control.sensorless_dither_hz:g} Hz "
                 f"({MIN_SAMPLES_PER_PERIOD:g} samples per period); lower it or set "
                 "sensorless_dither_a = 0")
    if (control.sensorless_dither_a > control.max_current_a / 2
            and not t.problems.any_of("control.sensorless_dither_a", "control.max_current_a")):
        t.report("sensorless_dither_a", f"{control.sensorless_dither_a:g} A is more than half "
                 f"of control.max_current_a ({control.max_current_a:g} A)")
    t.done()
    return control


def _model(t: LayeredTable) -> ModelConfig:
    mo = ModelConfig()
    model = ModelConfig(
        motor_damping_nm_s_per_rad=t.number("motor_damping_nm_s_per_rad",
                                            mo.motor_damping_nm_s_per_rad, min=0.0, max=1.0),
        gear_coulomb_n=t.number("gear_coulomb_n", mo.gear_coulomb_n, min=0.0, max=20.0),
        rail_coulomb_n=t.number("rail_coulomb_n", mo.rail_coulomb_n, min=0.0, max=20.0),
        friction_velocity_m_s=t.number("friction_velocity_m_s", mo.friction_velocity_m_s,
                                       positive=True, max=0.1),
        belt_stiffness_n_per_m=t.number("belt_stiffness_n_per_m", mo.belt_stiffness_n_per_m,
                                        positive=True),
        belt_damping_n_s_per_m=t.number("belt_damping_n_s_per_m", mo.belt_damping_n_s_per_m,
                                        min=0.0, max=1000.0),
        torque_constant_nm_per_a=t.number("torque_constant_nm_per_a",
                                          mo.torque_constant_nm_per_a, min=0.0, max=1.0),
        kt_check=t.boolean("kt_check", mo.kt_check),
        kt_warn_pct=t.number("kt_warn_pct", mo.kt_warn_pct, positive=True, max=50.0),
        kt_derate_pct=t.number("kt_derate_pct", mo.kt_derate_pct, positive=True, max=50.0),
        kt_derate_max_pct=t.number("kt_derate_max_pct", mo.kt_derate_max_pct, min=0.0,
                                   max=20.0),
        kt_trip_pct=t.number("kt_trip_pct", mo.kt_trip_pct, positive=True, max=100.0),
    )
    _kt_bands(t, model)
    t.done()
    return model


def _kt_bands(t: LayeredTable, m: ModelConfig) -> None:
    """The force-per-amp check's bands must nest: warn <= derate < trip."""
    keys = ("model.kt_warn_pct", "model.kt_derate_pct", "model.kt_trip_pct")
    if t.problems.any_of(*keys):
        return
    if m.kt_derate_pct < m.kt_warn_pct:
        t.report("kt_derate_pct", f"{m.kt_derate_pct:g} % is inside kt_warn_pct "
                 f"({m.kt_warn_pct:g} %): a derate must come after its warning")
    if m.kt_trip_pct <= m.kt_derate_pct:
        t.report("kt_trip_pct", f"{m.kt_trip_pct:g} % is not beyond kt_derate_pct "
                 f"({m.kt_derate_pct:g} %)")


def _estop(t: LayeredTable) -> EstopConfig:
    d = EstopConfig()
    e = EstopConfig(enabled=t.boolean("enabled", d.enabled),
                    gpio=t.integer("gpio", d.gpio, min=0, max=27))  # the Pi's BCM 0..27
    t.done()
    return e


def _centring(t: LayeredTable) -> CentringParams:
    """``[centring]``: lengths in m within the rail, rates in Hz (control/centring.py)."""
    d = CentringParams()
    before = len(t.problems)
    c = CentringParams(
        enabled=t.boolean("enabled", d.enabled),
        travel_m=t.number("travel_m", d.travel_m, positive=True, max=0.2),
        centre_m=t.number("centre_m", d.centre_m, positive=True, max=0.2) if t.has(
            "centre_m") else d.centre_m,
        band_m=t.number("band_m", d.band_m, positive=True, max=0.1),
        clear_m=t.number("clear_m", d.clear_m, positive=True, max=0.1),
        urgent_m=t.number("urgent_m", d.urgent_m, min=0.0, max=0.1),
        tau_s=t.number("tau_s", d.tau_s, positive=True, max=60.0),
        arm_speed_m_s=t.number("arm_speed_m_s", d.arm_speed_m_s, positive=True, max=1.0),
        settle_s=t.number("settle_s", d.settle_s, min=0.0, max=60.0),
        rate_hz=t.number("rate_hz", d.rate_hz, positive=True, max=50.0),
        update_hz=t.number("update_hz", d.update_hz, positive=True, max=200.0),
    )
    t.done()
    if len(t.problems) == before:
        for key, problem in parse_problems(c):
            t.report(key, problem)
    return c


def _ft300(t: LayeredTable) -> Ft300Config:
    d = Ft300Config()
    ft = Ft300Config(
        enabled=t.boolean("enabled", d.enabled),
        port=t.string("port", d.port),
        axis_sign=t.integer("axis_sign", d.axis_sign),
        stall_after_s=t.number("stall_after_s", d.stall_after_s, positive=True, max=10.0),
        invalid_after_s=t.number("invalid_after_s", d.invalid_after_s, positive=True,
                                 max=10.0),
        tare_on_start=t.boolean("tare_on_start", d.tare_on_start),
    )
    t.done()
    if ft.axis_sign not in (1, -1) and not t.problems.any_of("ft300.axis_sign"):
        t.report("axis_sign", f"must be +1 or -1, got {ft.axis_sign}")
    if ft.enabled and not ft.port.strip():
        t.report("port", "names no serial port (e.g. /dev/ttyUSB0)")
    if ft.invalid_after_s < ft.stall_after_s and not t.problems.any_of(
            "ft300.invalid_after_s", "ft300.stall_after_s"):
        t.report("invalid_after_s", f"must be >= ft300.stall_after_s ({ft.stall_after_s:g} s)")
    return ft


def _cross_check(root: LayeredTable, bus: BusConfig, motor: MotorConfig, sim: SimConfig,
                 control: ControlConfig, ft300: Ft300Config, safety: SafetyConfig) -> None:
    p = root.problems
    if sim.enabled and bus.interface != "virtual" and not p.any_of("bus.interface"):
        root.report("sim.enabled", "the virtual plant needs bus.interface = 'virtual'")
    if sim.enabled and ft300.enabled:
        root.report("ft300.enabled", "the virtual plant brings its own FT300 model: "
                    "set ft300.enabled = false with sim.enabled = true")
    top = safety.setpoint_max_n()
    if control.force_n > top and not p.any_of(
            "control.force_n", "safety.force_limit_n", "safety.setpoint_margin_n"):
        root.report("control.force_n", f"must be at most safety.force_limit_n less "
                    f"safety.setpoint_margin_n ({top:g} N)")
    if p.any_of("motor.profile"):
        return
    try:
        peak = load_profile(motor.profile).motor.peak_current_a
    except ConfigError as exc:
        root.report("motor.profile", exc.message)
        return
    if control.max_current_a > peak and not p.any_of("control.max_current_a"):
        root.report("control.max_current_a",
                    f"must not exceed the profile's peak current {peak:g} A")
    if control.transient_current_a > peak and not p.any_of("control.transient_current_a"):
        root.report("control.transient_current_a",
                    f"must not exceed the profile's peak current {peak:g} A")


def _link(t: LayeredTable) -> LinkSection:
    values: dict[str, dict[str, Any]] = {"session": {}, "service": {}}
    for part, cls in (("session", LinkConfig), ("service", LinkServiceConfig)):
        for f in fields(cls):
            if not t.has(f.name):
                continue
            default = getattr(cls(), f.name)
            if isinstance(default, bool):
                values[part][f.name] = t.boolean(f.name, default)
            elif isinstance(default, int):
                values[part][f.name] = t.integer(f.name, default)
            elif isinstance(default, float):
                values[part][f.name] = t.number(f.name, default)
            elif isinstance(default, tuple):
                values[part][f.name] = _strings(t, f.name)
            else:
                values[part][f.name] = t.string(f.name, "")
    t.done()
    session = values["session"]
    if session.get("enabled") and session.get("mode", "peer") == "peer" and not session.get(
            "listen"):
        session["listen"] = DEFAULT_LISTEN  # reachable where every far-end tool dials
    before = len(t.problems)
    section = LinkSection(_validated(LinkConfig, session, t, before),
                          _validated(LinkServiceConfig, values["service"], t, before))
    if len(t.problems) == before:
        for key, problem in exposure_problems(section.session, section.service):
            t.report(key.removeprefix("link."), problem)
    return section


_D = TypeVar("_D", LinkConfig, LinkServiceConfig)


def _validated(cls: type[_D], values: dict[str, Any], t: LayeredTable, before: int) -> _D:
    """``cls(**values)``, whose construction validates; its first complaint becomes a
    problem at its key (unless a value was already wrong), and the defaults stand in."""
    try:
        return cls(**values)
    except ConfigError as exc:
        if len(t.problems) == before:
            t.report(exc.key.removeprefix("link.") or "enabled",
                     exc.message.removeprefix(f"{exc.key}: "))
        return cls()


def _rates(t: LayeredTable, name: str, default: tuple[float, ...]) -> tuple[float, ...]:
    """A list of loop rates (Hz), each 10 .. 2000; from an override, comma-separated."""
    raw = t.raw(name, list(default))
    if isinstance(raw, str):
        try:
            raw = [float(part) for part in raw.split(",") if part.strip()]
        except ValueError:
            t.report(name, f"must be a list of rates in Hz, got {raw!r}")
            return default
    if not isinstance(raw, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in raw):
        t.report(name, f"must be a list of rates in Hz, got {raw!r}")
        return default
    bad = [x for x in raw if not 10.0 <= x <= 2000.0]
    if bad:
        t.report(name, f"rates must be within 10 .. 2000 Hz, got {bad}")
        return default
    return tuple(sorted((float(x) for x in raw), reverse=True))


def _strings(t: LayeredTable, name: str) -> tuple[str, ...]:
    """A list of strings; from an override, comma-separated text."""
    raw = t.raw(name, [])
    if isinstance(raw, str):
        raw = [part.strip() for part in raw.split(",") if part.strip()]
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        t.report(name, f"must be a list of strings, got {raw!r}")
        return ()
    return tuple(raw)


def _optional(t: Table, name: str) -> float | None:
    return t.number(name, min=0.0, max=GAIN_BOUNDS.get(name)) if t.has(name) else None


__all__ = ["collect"]
