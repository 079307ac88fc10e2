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
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from ..config.persisted import INTEGER_KEYS as INTEGER_KEYS
from ..config.persisted import PARAM_IDS as PARAM_IDS
from ..config.persisted import ParamStore as ParamStore
from ..config.persisted import ParamStoreError as ParamStoreError
from ..config.persisted import value_text as value_text
from .dialect import qdd as mav2

PARAM_ID_LEN = 16
PARAM_TYPE = mav2.MAV_PARAM_TYPE_REAL32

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


__all__ = ["INTEGER_KEYS", "PARAM_IDS", "PARAM_ID_LEN", "PARAM_TYPE", "ParamEntry",
           "ParamStore", "ParamStoreError", "ParamTable", "addressed_to", "short_float32",
           "value_text"]
