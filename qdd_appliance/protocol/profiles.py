"""Firmware profiles: the data that pins one motor model and protocol family.

Every scale factor, range and id rule of the AK protocol lives in
``firmware_profiles/*.toml``; nothing in code repeats them. A profile loads into a
frozen, validated :class:`FirmwareProfile`; an error names the file and the key.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ..config.tomlread import Table, load_toml
from ..errors import ProfileError

Family = Literal["servo", "mit-v1", "mit-v3"]
StatusMode = Literal["periodic", "query-reply"]
TempEncoding = Literal["raw", "minus40", "scaled100"]

FAMILIES: tuple[str, ...] = ("servo", "mit-v1", "mit-v3")


@dataclass(frozen=True, slots=True)
class MotorConstants:
    gear_ratio: float
    pole_pairs: int
    torque_constant_nm_per_a: float  # motor side, as the paper's K_t
    rated_current_a: float
    peak_current_a: float
    phase_resistance_ohm: float
    rotor_inertia_kg_m2: float
    default_motor_id: int
    current_loop_tau_s: float  # the firmware's q-current loop as a first-order lag

    @property
    def output_torque_per_amp(self) -> float:
        return self.torque_constant_nm_per_a * self.gear_ratio

    def erpm_to_output_rad_s(self, erpm: float) -> float:
        return erpm * 2.0 * 3.141592653589793 / (60.0 * self.pole_pairs * self.gear_ratio)

    def output_rad_s_to_erpm(self, rad_s: float) -> float:
        return rad_s * 60.0 * self.pole_pairs * self.gear_ratio / (2.0 * 3.141592653589793)


@dataclass(frozen=True, slots=True)
class ServoScales:
    """Servo-mode command packing (manual's packet 0-6)."""

    duty_scale: float  # int32 = duty * duty_scale
    duty_max: float
    current_scale: float  # int32 = amps * current_scale
    current_max_a: float
    brake_current_max_a: float
    erpm_max: float
    position_scale: float  # int32 = degrees * position_scale
    position_max_deg: float
    pv_speed_lsb_erpm: float  # int16 = ERPM / pv_speed_lsb_erpm
    pv_accel_lsb_erpm_s2: float
    origin_modes: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class StatusScales:
    """The 8-byte servo-format status frame (also MIT V3 feedback)."""

    position_deg_per_lsb: float
    speed_erpm_per_lsb: float
    current_a_per_lsb: float
    mode: StatusMode
    periodic_hz: float
    speed_filter_tau_s: float  # first-order filter on the reported speed


@dataclass(frozen=True, slots=True)
class MitRanges:
    """MIT-mode packing: ranges and bit widths."""

    p_min: float
    p_max: float
    v_min: float
    v_max: float
    kp_min: float
    kp_max: float
    kd_min: float
    kd_max: float
    t_min: float
    t_max: float
    p_bits: int
    v_bits: int
    kp_bits: int
    kd_bits: int
    t_bits: int
    reply_effort: Literal["torque", "current"]
    reply_effort_min: float
    reply_effort_max: float
    temperature: TempEncoding


@dataclass(frozen=True, slots=True)
class IdRule:
    """How arbitration ids are formed: ``(base | motor_id)`` on 11 or 29 bits."""

    command_base: int  # servo: packet type goes in bits 8-15 on top of this
    reply_base: int
    reply_adds_motor_id: bool
    reply_payload_motor_id: bool  # MIT V1/V2: D0 of the reply is the driver id
    extended: bool

    def reply_id(self, motor_id: int) -> int:
        return self.reply_base | (motor_id if self.reply_adds_motor_id else 0)


@dataclass(frozen=True, slots=True)
class FirmwareProfile:
    name: str
    path: str
    motor_model: str
    family: Family
    description: str
    sources: str
    motor: MotorConstants
    ids: IdRule
    status: StatusScales
    servo: ServoScales | None
    mit: MitRanges | None
    command_timeout_ms: int
    error_codes: dict[int, str]

    def error_name(self, code: int) -> str:
        return self.error_codes.get(code, f"unknown error code {code}")

    @property
    def current_limit_a(self) -> float:
        """The largest current the driver may command (peak rating of the motor)."""
        return self.motor.peak_current_a


def profile_dirs() -> list[Path]:
    """Where profiles are looked for, in order."""
    dirs: list[Path] = []
    env = os.environ.get("QDD_PROFILE_DIR")
    if env:
        dirs.append(Path(env))
    dirs.append(Path(__file__).resolve().parents[2] / "firmware_profiles")
    dirs.append(Path(sys.prefix) / "share" / "qdd-appliance" / "firmware_profiles")
    return dirs


def available_profiles() -> list[str]:
    names: set[str] = set()
    for d in profile_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def find_profile(name_or_path: str) -> Path:
    """Resolve a profile name (``ak60-6-servo``) or a path to a TOML file."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or os.sep in name_or_path:
        if candidate.is_file():
            return candidate
        raise ProfileError("profile file not found", source=name_or_path)
    for d in profile_dirs():
        p = d / f"{name_or_path}.toml"
        if p.is_file():
            return p
    known = ", ".join(available_profiles()) or "none found"
    raise ProfileError(f"unknown firmware profile (known: {known})", source=name_or_path)


def load_profile(name_or_path: str) -> FirmwareProfile:
    path = find_profile(name_or_path)
    return parse_profile(load_toml(path, ProfileError), source=str(path))


def parse_profile(data: dict[str, object], *, source: str) -> FirmwareProfile:
    root = Table(data, source=source, error=ProfileError)
    head = root.table("profile")
    family = head.string("family", choices=FAMILIES)
    prof_name = head.string("name")
    model = head.string("motor")
    description = head.string("description", "")
    sources = head.string("sources", "")
    head.done()

    motor = _motor(root.table("motor"))
    ids = _ids(root.table("ids"))
    status = _status(root.table("status"))
    servo = _servo(root.table("servo")) if family == "servo" else None
    mit = _mit(root.table("mit")) if family.startswith("mit") else None
    if family == "mit-v1" and ids.extended:
        raise root.fail("ids.extended", "MIT V1/V2 firmware uses standard (11-bit) ids")
    if family in ("servo", "mit-v3") and not ids.extended:
        raise root.fail("ids.extended", f"{family} firmware uses extended (29-bit) ids")

    timeout = root.table("timeout")
    command_timeout_ms = timeout.integer("command_timeout_ms", min=0, max=60000)
    timeout.done()

    errors_tbl = root.table("errors")
    codes: dict[int, str] = {}
    for key, value in errors_tbl.items().items():
        if not key.isdigit() or int(key) > 255:
            raise errors_tbl.fail(key, "error-code keys must be integers 0-255")
        if not isinstance(value, str):
            raise errors_tbl.fail(key, "error-code names must be strings")
        codes[int(key)] = value
    if codes.get(0) is None:
        raise errors_tbl.fail("0", "the table must name code 0 (no error)")
    root.done()
    return FirmwareProfile(
        name=prof_name,
        path=source,
        motor_model=model,
        family=family,  # type: ignore[arg-type]
        description=description,
        sources=sources,
        motor=motor,
        ids=ids,
        status=status,
        servo=servo,
        mit=mit,
        command_timeout_ms=command_timeout_ms,
        error_codes=codes,
    )


def _motor(t: Table) -> MotorConstants:
    m = MotorConstants(
        gear_ratio=t.number("gear_ratio", positive=True),
        pole_pairs=t.integer("pole_pairs", min=1, max=100),
        torque_constant_nm_per_a=t.number("torque_constant_nm_per_a", positive=True),
        rated_current_a=t.number("rated_current_a", positive=True),
        peak_current_a=t.number("peak_current_a", positive=True),
        phase_resistance_ohm=t.number("phase_resistance_ohm", positive=True),
        rotor_inertia_kg_m2=t.number("rotor_inertia_kg_m2", positive=True),
        default_motor_id=t.integer("default_motor_id", min=0, max=255),
        current_loop_tau_s=t.number("current_loop_tau_s", 2.0e-4, positive=True, max=0.01),
    )
    if m.peak_current_a < m.rated_current_a:
        raise t.fail("peak_current_a", "must not be below rated_current_a")
    t.done()
    return m


def _ids(t: Table) -> IdRule:
    extended = t.boolean("extended")
    limit = 0x1FFFFFFF if extended else 0x7FF
    r = IdRule(
        command_base=t.integer("command_base", min=0, max=limit),
        reply_base=t.integer("reply_base", min=0, max=limit),
        reply_adds_motor_id=t.boolean("reply_adds_motor_id"),
        reply_payload_motor_id=t.boolean("reply_payload_motor_id"),
        extended=extended,
    )
    t.done()
    return r


def _status(t: Table) -> StatusScales:
    s = StatusScales(
        position_deg_per_lsb=t.number("position_deg_per_lsb", positive=True),
        speed_erpm_per_lsb=t.number("speed_erpm_per_lsb", positive=True),
        current_a_per_lsb=t.number("current_a_per_lsb", positive=True),
        mode=t.string("mode", choices=("periodic", "query-reply")),  # type: ignore[arg-type]
        periodic_hz=t.number("periodic_hz", min=1, max=500),
        speed_filter_tau_s=t.number("speed_filter_tau_s", 5.0e-4, min=0.0, max=0.05),
    )
    t.done()
    return s


def _servo(t: Table) -> ServoScales:
    s = ServoScales(
        duty_scale=t.number("duty_scale", positive=True),
        duty_max=t.number("duty_max", positive=True, max=1.0),
        current_scale=t.number("current_scale", positive=True),
        current_max_a=t.number("current_max_a", positive=True),
        brake_current_max_a=t.number("brake_current_max_a", positive=True),
        erpm_max=t.number("erpm_max", positive=True),
        position_scale=t.number("position_scale", positive=True),
        position_max_deg=t.number("position_max_deg", positive=True),
        pv_speed_lsb_erpm=t.number("pv_speed_lsb_erpm", positive=True),
        pv_accel_lsb_erpm_s2=t.number("pv_accel_lsb_erpm_s2", positive=True),
        origin_modes=t.int_list("origin_modes"),
    )
    for name, value in (
        ("duty_scale", s.duty_scale * s.duty_max),
        ("current_scale", s.current_scale * s.current_max_a),
        ("erpm_max", s.erpm_max),
        ("position_scale", s.position_scale * s.position_max_deg),
    ):
        if value > 2**31 - 1:
            raise t.fail(name, "scaled maximum does not fit an int32")
    t.done()
    return s


def _mit(t: Table) -> MitRanges:
    def pair(lo: str, hi: str) -> tuple[float, float]:
        a, b = t.number(lo), t.number(hi)
        if not a < b:
            raise t.fail(hi, f"must be greater than {lo}")
        return a, b

    p = pair("p_min", "p_max")
    v = pair("v_min", "v_max")
    kp = pair("kp_min", "kp_max")
    kd = pair("kd_min", "kd_max")
    tq = pair("t_min", "t_max")
    eff = pair("reply_effort_min", "reply_effort_max")
    bits = {name: t.integer(name, min=1, max=16) for name in
            ("p_bits", "v_bits", "kp_bits", "kd_bits", "t_bits")}
    layout = {"p_bits": 16, "v_bits": 12, "kp_bits": 12, "kd_bits": 12, "t_bits": 12}
    for name, width in layout.items():  # name the key that is wrong, not always p_bits
        if bits[name] != width:
            raise t.fail(name, f"must be {width}: the AK MIT frame layout is fixed at "
                               "16/12/12/12/12 bits")
    m = MitRanges(
        p_min=p[0], p_max=p[1], v_min=v[0], v_max=v[1], kp_min=kp[0], kp_max=kp[1],
        kd_min=kd[0], kd_max=kd[1], t_min=tq[0], t_max=tq[1],
        reply_effort=t.string("reply_effort", choices=("torque", "current")),  # type: ignore[arg-type]
        reply_effort_min=eff[0], reply_effort_max=eff[1],
        temperature=t.string("temperature", choices=("raw", "minus40", "scaled100")),  # type: ignore[arg-type]
        **bits,
    )
    t.done()
    return m
