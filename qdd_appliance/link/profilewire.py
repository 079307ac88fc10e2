"""Force profiles on the wire: QDD_FORCE_PROFILE_ITEMs and their CRC. Pure code.

The scheme (``dialect/qdd.xml``, at the top): item 0 is ``QDD_PROFILE_ITEM_START``
(param1: the start force), items 1 .. count-1 are the segments of
:mod:`qdd_appliance.control.forceprofile` in order, their fields as params 1-4
(unused: 0), at most :data:`MAX_SEGMENTS`; MAV_CMD_QDD_PLAY_PROFILE names the profile
id and the CRC (:func:`items_crc`, MAVLink's CRC-16/MCRF4XX over each item's
:data:`CRC_LAYOUT` in index order).

:func:`encode` makes the items of a :class:`ForceProfile` (a CSV's profile is a
chain of Ramps, so either file format goes); :func:`decode` makes the profile of a
complete, ordered set of items, or raises :class:`~qdd_appliance.errors.FrameError`
naming the item and what is wrong with it (an unknown kind, a number that is not
finite, a duration, rate, frequency or width that is not positive, an unused param
that is not 0). Numbers travel as float32.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import fields

from ..control.forceprofile import Breathing, ForceProfile, Hold, Ramp, Segment, Sine, Step
from ..errors import FrameError
from .dialect import qdd as mav2

Item = mav2.MAVLink_qdd_force_profile_item_message

MAX_SEGMENTS = 32
MAX_ITEMS = MAX_SEGMENTS + 1  # the start, then the segments
MAX_PROFILE_ID = 65534
#: QDD_PROBE_STATE.profile_id of a profile loaded on the appliance itself (not uploaded)
LOCAL_PROFILE_ID = 65535
#: QDD_PROBE_STATE.profile_segment when no profile plays
NO_SEGMENT = 255
#: what the CRC covers of each item: profile_id, index, count, kind, param1..param4
CRC_LAYOUT = struct.Struct("<HBBBffff")

#: the segment class of each item kind, and back
SEGMENTS: dict[int, type[Segment]] = {
    mav2.QDD_PROFILE_ITEM_HOLD: Hold, mav2.QDD_PROFILE_ITEM_RAMP: Ramp,
    mav2.QDD_PROFILE_ITEM_STEP: Step, mav2.QDD_PROFILE_ITEM_SINE: Sine,
    mav2.QDD_PROFILE_ITEM_BREATHING: Breathing,
}
KINDS = {cls: kind for kind, cls in SEGMENTS.items()}
#: the params (by field name) that must be above 0
_POSITIVE = frozenset({"duration_s", "rate_n_s", "hz", "width_deg"})


def kind_name(kind: int) -> str:
    """``RAMP`` for QDD_PROFILE_ITEM_RAMP; the number for an unknown kind."""
    entry = mav2.enums["QDD_PROFILE_ITEM"].get(kind)
    if entry is None or kind == mav2.QDD_PROFILE_ITEM_ENUM_END:
        return f"kind {kind}"
    return entry.name.removeprefix("QDD_PROFILE_ITEM_")


def _params(values: Sequence[float]) -> list[float]:
    return [float(v) for v in values] + [0.0] * (4 - len(values))


def encode(profile: ForceProfile, profile_id: int, *, target_system: int,
           target_component: int) -> list[Item]:
    """The items of ``profile`` under ``profile_id`` (FrameError: too many segments, or an
    id outside 1..65534)."""
    if not (isinstance(profile_id, int) and 1 <= profile_id <= MAX_PROFILE_ID):
        raise FrameError(f"profile id {profile_id!r} is not in 1..{MAX_PROFILE_ID}")
    n = len(profile.segments)
    if not 1 <= n <= MAX_SEGMENTS:
        raise FrameError(f"the profile has {n} segments; the link carries 1..{MAX_SEGMENTS}")
    count = n + 1
    rows = [(mav2.QDD_PROFILE_ITEM_START, _params([profile.start_n]))]
    rows += [(KINDS[type(seg)], _params([getattr(seg, f.name) for f in fields(seg)]))
             for seg in profile.segments]
    return [Item(target_system, target_component, profile_id, i, count, kind, *p)
            for i, (kind, p) in enumerate(rows)]


def items_crc(items: Sequence[Item]) -> int:
    """CRC-16/MCRF4XX of ``items`` as they are (in the order given, index order for the
    PLAY command)."""
    crc = mav2.x25crc()
    for it in items:
        crc.accumulate(CRC_LAYOUT.pack(it.profile_id, it.index, it.count, it.kind,
                                       it.param1, it.param2, it.param3, it.param4))
    return int(crc.crc)


def _segment(it: Item) -> Segment:
    cls = SEGMENTS.get(it.kind)
    if cls is None:
        raise FrameError(f"item {it.index}: unknown segment kind {it.kind} (known: "
                         f"{', '.join(f'{k} {kind_name(k)}' for k in SEGMENTS)})")
    names = [f.name for f in fields(cls)]
    values = [float(it.param1), float(it.param2), float(it.param3), float(it.param4)]
    for j, v in enumerate(values):
        if j >= len(names) and v != 0.0:
            raise FrameError(f"item {it.index} ({kind_name(it.kind)}): param{j + 1} is "
                             f"unused and must be 0, got {v:g}")
    for j, (name, v) in enumerate(zip(names, values, strict=False)):
        if not math.isfinite(v):
            raise FrameError(f"item {it.index} ({kind_name(it.kind)}): param{j + 1} "
                             f"({name}) is not finite: {v}")
        if name in _POSITIVE and v <= 0.0:
            raise FrameError(f"item {it.index} ({kind_name(it.kind)}): param{j + 1} "
                             f"({name}) must be positive, got {v:g}")
    if cls is Breathing and values[2] >= 360.0:
        raise FrameError(f"item {it.index} (BREATHING): param3 (width_deg) must be below "
                         f"360, got {values[2]:g}")
    return cls(*values[:len(names)])


def decode(items: Sequence[Item], *, name: str = "") -> ForceProfile:
    """The profile of ``items``: complete and in index order (the upload checks that);
    FrameError naming the first item that is wrong."""
    if not items:
        raise FrameError("no items")
    start = items[0]
    if start.kind != mav2.QDD_PROFILE_ITEM_START:
        raise FrameError(f"item 0 is {kind_name(start.kind)}, not START")
    for j, v in enumerate((start.param2, start.param3, start.param4), start=2):
        if v != 0.0:
            raise FrameError(f"item 0 (START): param{j} is unused and must be 0, got {v:g}")
    start_n = float(start.param1)
    if not (math.isfinite(start_n) and start_n > 0.0):
        raise FrameError(f"item 0 (START): param1 (the start force) must be a positive "
                         f"number, got {start_n:g}")
    if len(items) < 2:
        raise FrameError("a profile needs at least one segment after START")
    for it in items[1:]:
        if it.kind == mav2.QDD_PROFILE_ITEM_START:
            raise FrameError(f"item {it.index}: START is item 0 only")
    return ForceProfile(start_n, tuple(_segment(it) for it in items[1:]), name=name)


__all__ = ["CRC_LAYOUT", "KINDS", "LOCAL_PROFILE_ID", "MAX_ITEMS", "MAX_PROFILE_ID",
           "MAX_SEGMENTS", "NO_SEGMENT", "SEGMENTS", "Item", "decode", "encode",
           "items_crc", "kind_name"]
