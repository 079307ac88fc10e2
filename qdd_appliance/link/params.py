"""The MAVLink parameter table of the appliance, and its persistence on disk.

Parameter ids (at most 16 characters; stable: an id is never reused for another key)
map the appliance's dotted keys (:meth:`Appliance.parameters`); :data:`PARAM_IDS`
is the table, in the order PARAM_REQUEST_LIST answers. ``CTL_*`` are control
(``control.force_n`` and the PID gains, present only when the controller has a PID),
``SAF_*`` the safety thresholds (``safety.*``, bounds in :mod:`..safety.limits`). A
key the appliance offers without an id here is not exposed (:attr:`ParamTable.unmapped`).

Every value is ``MAV_PARAM_TYPE_REAL32`` on the wire; the integer keys
(``SAF_ENC_GLITCH``, ``SAF_STAT_TMO``, ``SAF_BUS_ERR_LIM``, ``SAF_DL_BURST``) take
whole numbers only (the appliance refuses others). A value set arrives as float32:
it is read as the shortest decimal that is the same float32 (``0.049``, not
``0.04899999871850014``), so what is applied and persisted is what the operator typed.

The protocol (the link service does the I/O): PARAM_REQUEST_LIST -> one
PARAM_VALUE per entry with ``param_count`` / ``param_index``; PARAM_REQUEST_READ by
index (``param_index >= 0``) or id; PARAM_SET -> :meth:`Appliance.submit_param`, and
the answer is PARAM_VALUE with the new value when accepted, the unchanged old one and
a STATUSTEXT naming the reason when refused. The table does not change at run time.

:class:`ParamStore` keeps accepted sets across reboots: a small TOML file, one
``section.key = value`` line per parameter (the config's own dotted keys), written
atomically (a temporary file in the same directory, fsync, ``os.replace``, fsync of
the directory), so a crash leaves the old file or the new one, never half of one.
:meth:`ParamStore.load` returns ``(dotted key, text)`` pairs for the runner to apply
as configuration overrides; an unreadable file, an unknown key or a bad value is
reported in :attr:`ParamStore.problems` and skipped, key by key, never raised.
"""

from __future__ import annotations

import contextlib
import math
import struct
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path

from ..errors import LinkError
from ..safety.limits import BOUNDS as SAFETY_BOUNDS
from ..safety.limits import SafetyConfig
from .atomicfile import temporaries, write_atomically
from .dialect import qdd as mav2

PARAM_ID_LEN = 16
PARAM_TYPE = mav2.MAV_PARAM_TYPE_REAL32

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


def short_float32(value: float) -> float:
    """The shortest decimal that rounds to the same float32 as ``value``."""
    if not math.isfinite(value):
        return value
    (f32,) = struct.unpack("<f", struct.pack("<f", value))
    for digits in range(1, 10):
        candidate = float(f"{f32:.{digits}g}")
        with contextlib.suppress(OverflowError):  # rounded up past the float32 range
            if struct.pack("<f", candidate) == struct.pack("<f", f32):
                return candidate
    return float(f32)  # pragma: no cover - 9 significant digits always round-trip


def value_text(key: str, value: float) -> str:
    """``value`` as configuration text for ``key`` (whole numbers for integer keys)."""
    if key in INTEGER_KEYS and value == math.floor(value):
        return str(int(value))
    return repr(float(value))


ParamRequest = (mav2.MAVLink_param_request_list_message | mav2.MAVLink_param_request_read_message
                | mav2.MAVLink_param_set_message)


def addressed_to(msg: ParamRequest, system_id: int, component_id: int) -> bool:
    """Whether a PARAM_* request targets us (or is broadcast: 0)."""
    return (msg.target_system in (0, system_id)
            and msg.target_component in (0, component_id))


@dataclass(frozen=True, slots=True)
class ParamEntry:
    key: str  # the appliance's dotted key
    param_id: str
    index: int


class ParamTable:
    """The parameters the appliance offers that have an id, in :data:`PARAM_IDS` order."""

    def __init__(self, keys: Iterable[str]) -> None:
        offered = set(keys)
        self.entries = tuple(ParamEntry(k, pid, i) for i, (k, pid) in enumerate(
            (k, pid) for k, pid in PARAM_IDS.items() if k in offered))
        self.unmapped = tuple(sorted(offered - PARAM_IDS.keys()))
        self._by_id = {e.param_id: e for e in self.entries}
        self._by_key = {e.key: e for e in self.entries}

    def __len__(self) -> int:
        return len(self.entries)

    def by_id(self, param_id: str) -> ParamEntry | None:
        return self._by_id.get(param_id)

    def by_key(self, key: str) -> ParamEntry | None:
        return self._by_key.get(key)

    def lookup(self, param_id: str, param_index: int) -> ParamEntry | None:
        """PARAM_REQUEST_READ's rule: the index when >= 0, else the id."""
        if param_index >= 0:
            return self.entries[param_index] if param_index < len(self.entries) else None
        return self.by_id(param_id)

    def value_message(self, entry: ParamEntry, value: float
                      ) -> mav2.MAVLink_param_value_message:
        return mav2.MAVLink_param_value_message(
            entry.param_id.encode("ascii"), float(value), PARAM_TYPE, len(self.entries),
            entry.index)

    def list_messages(self, values: Mapping[str, float]
                      ) -> list[mav2.MAVLink_param_value_message]:
        """PARAM_REQUEST_LIST's answer: every entry (NaN for a value not offered now)."""
        return [self.value_message(e, values.get(e.key, math.nan)) for e in self.entries]

    def parse_set(self, msg: mav2.MAVLink_param_set_message) -> tuple[ParamEntry, float] | str:
        """A PARAM_SET as (entry, value), or why it cannot be applied."""
        entry = self.by_id(str(msg.param_id))
        if entry is None:
            return f"unknown parameter {str(msg.param_id)!r}"
        value = float(msg.param_value)
        if not math.isfinite(value):
            return f"{entry.param_id}: must be a finite number, got {value!r}"
        return entry, short_float32(value)


# -- persistence ------------------------------------------------------------------------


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
        lines = ["# Parameters set over the link (qdd_appliance/link/params.py), applied at",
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


__all__ = ["INTEGER_KEYS", "PARAM_IDS", "PARAM_ID_LEN", "PARAM_TYPE", "ParamEntry",
           "ParamStore", "ParamStoreError", "ParamTable", "addressed_to", "short_float32",
           "value_text"]
