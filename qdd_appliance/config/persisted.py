"""Parameters set over the link, kept across reboots: :class:`ParamStore`.

The store and its key table (:data:`PARAM_IDS`) live with the configuration, which
applies the stored values at startup (:func:`~.app.with_persisted`); the MAVLink side
of the same table is :mod:`qdd_appliance.link.params`. A small TOML file, one
``section.key = value`` line per parameter, written atomically (a temporary file in the
same directory, fsync, ``os.replace``, fsync of the directory), so a crash leaves the
old file or the new one, never half of one. :meth:`ParamStore.load` returns
``(dotted key, text)`` pairs; an unreadable file, an unknown key or a bad value is
reported in :attr:`ParamStore.problems` and skipped, key by key, never raised.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import fields
from pathlib import Path

from ..errors import LinkError
from ..safety.limits import BOUNDS as SAFETY_BOUNDS
from ..safety.limits import SafetyConfig
from .atomicfile import temporaries, write_atomically

#: Dotted key -> MAVLink param id. Documented and stable: append, never rename.
PARAM_IDS: dict[str, str] = {
    "control.force_n": "CTL_FORCE",
    "control.kp": "CTL_KP",
    "control.ki": "CTL_KI",
    "control.kd": "CTL_KD",
    "safety.force_limit_n": "SAF_FORCE_LIM",
    "safety.tissue_stiffness_max_n_per_m": "SAF_TISSUE_K",
    "safety.force_guard_band_n": "SAF_GUARD_BAND",
    "safety.force_rate_limit_n_s": "SAF_FRATE_LIM",
    "safety.force_rate_debounce_s": "SAF_FRATE_DEB",
    "safety.setpoint_margin_n": "SAF_SP_MARGIN",
    "safety.force_tracking_n": "SAF_FTRACK_N",
    "safety.force_tracking_s": "SAF_FTRACK_S",
    "safety.travel_min_m": "SAF_TRAVEL_MIN",
    "safety.travel_max_m": "SAF_TRAVEL_MAX",
    "safety.end_zone_m": "SAF_ENDZONE",
    "safety.end_zone_speed_m_s": "SAF_ENDZONE_SPD",
    "safety.velocity_limit_m_s": "SAF_VEL_LIM",
    "safety.velocity_debounce_s": "SAF_VEL_DEB",
    "safety.encoder_jump_m": "SAF_ENC_JUMP",
    "safety.encoder_glitch_limit": "SAF_ENC_GLITCH",
    "safety.temp_derate_c": "SAF_TEMP_DERATE",
    "safety.temp_trip_c": "SAF_TEMP_TRIP",
    "safety.i2t_peak_s": "SAF_I2T_PEAK",
    "safety.status_timeout_periods": "SAF_STAT_TMO",
    "safety.frozen_status_s": "SAF_FROZEN_S",
    "safety.bus_error_limit": "SAF_BUS_ERR_LIM",
    "safety.ft_dropout_s": "SAF_FT_DROPOUT",
    "safety.ft_disagree_n": "SAF_FT_DISAG_N",
    "safety.ft_disagree_s": "SAF_FT_DISAG_S",
    "safety.deadline_burst": "SAF_DL_BURST",
    "safety.release_rate_n_s": "SAF_REL_RATE",
    "safety.release_timeout_s": "SAF_REL_TMO",
    "safety.fault_ramp_s": "SAF_FAULT_RAMP",
    "safety.stop_fade_s": "SAF_STOP_FADE",
    "safety.boot_timeout_s": "SAF_BOOT_TMO",
}

_SAFETY_DEFAULTS = SafetyConfig()
#: The keys whose values are whole numbers.
INTEGER_KEYS = frozenset(
    f"safety.{f.name}" for f in fields(SafetyConfig)
    if isinstance(getattr(_SAFETY_DEFAULTS, f.name), int)
    and not isinstance(getattr(_SAFETY_DEFAULTS, f.name), bool))


class ParamStoreError(LinkError):
    """The parameter store could not be written."""


def value_text(key: str, value: float) -> str:
    """``value`` as configuration text for ``key`` (whole numbers for integer keys)."""
    if key in INTEGER_KEYS and value == math.floor(value):
        return str(int(value))
    return repr(float(value))


def _check_value(key: str, value: object) -> str:
    """Why a stored value is unusable for ``key`` ("" when it is fine)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return f"{key}: must be a number, got {value!r}"
    v = float(value)
    if not math.isfinite(v):
        return f"{key}: must be finite, got {value!r}"
    if key in INTEGER_KEYS and v != math.floor(v):
        return f"{key}: must be a whole number, got {value!r}"
    name = key.removeprefix("safety.")
    if key.startswith("safety.") and name in SAFETY_BOUNDS:
        lo, hi = SAFETY_BOUNDS[name]
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            return f"{key}: {v:g} is outside {lo} .. {hi}"
    elif v < 0.0:
        return f"{key}: must not be negative, got {v:g}"
    return ""


def _flatten(data: Mapping[str, object], prefix: str = "") -> Iterable[tuple[str, object]]:
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            yield from _flatten(v, f"{key}.")
        else:
            yield key, v


class ParamStore:
    """Accepted parameter sets in a TOML file at ``path`` (see the module).

    Not thread-safe: one thread (the link service's) uses it.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.problems: list[str] = []  # from the last load()
        self.values: dict[str, float] = {}  # what is stored (after load() and set())

    @property
    def origin(self) -> str:
        """The origin to give the overrides from this store."""
        return f"persisted {self.path}"

    def load(self) -> list[tuple[str, str]]:
        """The stored ``(dotted key, text)`` pairs; problems go to :attr:`problems`."""
        self.problems = []
        self.values = {}
        for stale in self._temporaries():
            self.problems.append(f"{stale}: left by an interrupted save; ignored")
        try:
            data = tomllib.loads(self.path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return []
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            self.problems.append(f"{self.path}: unreadable, every stored parameter "
                                 f"ignored: {exc}")
            return []
        pairs: list[tuple[str, str]] = []
        for key, value in _flatten(data):
            if key not in PARAM_IDS:
                self.problems.append(f"{self.path}: {key}: not a link parameter; ignored")
                continue
            problem = _check_value(key, value)
            if problem:
                self.problems.append(f"{self.path}: {problem}; ignored")
                continue
            assert isinstance(value, int | float)
            self.values[key] = float(value)
            pairs.append((key, value_text(key, float(value))))
        return pairs

    def set(self, key: str, value: float) -> None:
        """Store one accepted value (with the others) atomically; ParamStoreError if the
        file cannot be written (the stored file is then unchanged)."""
        if key not in PARAM_IDS:
            raise ParamStoreError(f"{key}: not a link parameter")
        values = {**self.values, key: float(value)}
        self._write(values)
        self.values = values

    def render(self, values: Mapping[str, float]) -> str:
        lines = ["# Parameters set over the link (qdd_appliance/config/persisted.py), applied at",
                 "# startup over the configuration. Written atomically: edit with care.", ""]
        for key in sorted(values, key=list(PARAM_IDS).index):
            lines.append(f"{key} = {value_text(key, values[key])}")
        return "\n".join(lines) + "\n"

    def _temporaries(self) -> list[Path]:
        return temporaries(self.path)

    def _write(self, values: Mapping[str, float]) -> None:
        try:
            write_atomically(self.path, self.render(values))
        except OSError as exc:
            raise ParamStoreError(f"cannot save parameters to {self.path}: {exc}") from exc

__all__ = ["INTEGER_KEYS", "PARAM_IDS", "ParamStore", "ParamStoreError", "value_text"]
