"""Force profile uploads as they arrive: :class:`ProfileUploads`. Pure, one thread (the
link service's).

QDD_FORCE_PROFILE_ITEMs addressed to us are kept by (sender system id, sender
component id, profile id), at most :data:`MAX_UPLOADS` profiles (the one touched
longest ago is forgotten first, counted) of at most :data:`~.profilewire.MAX_ITEMS`
items each, so no sender can make the appliance hold more. An item repeated with the
same contents is a harmless re-send; repeated with other contents it spoils the
upload. :meth:`ProfileUploads.take` (for MAV_CMD_QDD_PLAY_PROFILE) uses an upload up
and gives its :class:`~qdd_appliance.control.forceprofile.ForceProfile`, or the reason
it cannot: no items, items missing, repeated with other contents, counts that
disagree, an index beyond the count, a wrong CRC, then what :func:`~.profilewire.decode`
finds wrong with an item.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

from ..control.forceprofile import ForceProfile
from ..errors import FrameError
from .profilewire import LOCAL_PROFILE_ID, MAX_ITEMS, Item, decode, items_crc

MAX_UPLOADS = 4
MAX_PROBLEMS = 4  # problems kept per upload (the first ones)

UploadKey = tuple[int, int, int]  # sender sysid, sender compid, profile id


def _contents(it: Item) -> tuple[float | int, ...]:
    return (it.count, it.kind, it.param1, it.param2, it.param3, it.param4)


def _same(a: Item, b: Item) -> bool:
    """Equal contents (NaN in the same place counts as equal: a re-send is a copy)."""
    return all(x == y or (x != x and y != y) for x, y in zip(_contents(a), _contents(b),
                                                              strict=True))


@dataclass(slots=True)
class _Upload:
    items: dict[int, Item] = field(default_factory=dict)
    counts: set[int] = field(default_factory=set)
    problems: list[str] = field(default_factory=list)

    def problem(self, text: str) -> None:
        if len(self.problems) < MAX_PROBLEMS and text not in self.problems:
            self.problems.append(text)


@dataclass(slots=True)
class UploadCounters:
    items: int = 0  # items kept (re-sends included)
    not_for_us: int = 0
    forgotten: int = 0  # uploads forgotten unplayed to make room
    played: int = 0  # PLAYs that found a complete profile
    refused: int = 0  # PLAYs that did not


class ProfileUploads:
    """The uploads in progress of one appliance (``system_id``/``component_id``)."""

    def __init__(self, system_id: int, component_id: int, *,
                 capacity: int = MAX_UPLOADS) -> None:
        self.system_id, self.component_id, self.capacity = system_id, component_id, capacity
        self.counters = UploadCounters()
        self._uploads: OrderedDict[UploadKey, _Upload] = OrderedDict()

    def __len__(self) -> int:
        return len(self._uploads)

    def item(self, it: Item) -> bool:
        """Keep one item; False when it is addressed to somebody else (ignored)."""
        if not (it.target_system in (0, self.system_id)
                and it.target_component in (0, self.component_id)):
            self.counters.not_for_us += 1
            return False
        key = (it.get_srcSystem(), it.get_srcComponent(), int(it.profile_id))
        up = self._uploads.get(key)
        if up is None:
            while len(self._uploads) >= self.capacity:
                self._uploads.popitem(last=False)
                self.counters.forgotten += 1
            up = self._uploads[key] = _Upload()
        self._uploads.move_to_end(key)
        self.counters.items += 1
        index, count = int(it.index), int(it.count)
        up.counts.add(count)
        if not 2 <= count <= MAX_ITEMS:
            up.problem(f"count {count}: a profile has 2..{MAX_ITEMS} items (START and "
                       f"1..{MAX_ITEMS - 1} segments)")
        elif index >= count:
            up.problem(f"item {index} is beyond the count {count}")
        elif index in up.items and not _same(up.items[index], it):
            up.problem(f"item {index} arrived twice, with different contents")
        else:
            up.items[index] = it
        return True

    def take(self, sender: tuple[int, int], profile_id: int, crc: int
             ) -> tuple[ForceProfile | None, str]:
        """The profile ``profile_id`` of ``sender`` (used up), or None and why not."""
        up = self._uploads.pop((sender[0], sender[1], profile_id), None)
        profile, why = self._assemble(up, profile_id, crc)
        if profile is None:
            self.counters.refused += 1
        else:
            self.counters.played += 1
        return profile, why

    @staticmethod
    def _assemble(up: _Upload | None, profile_id: int, crc: int
                  ) -> tuple[ForceProfile | None, str]:
        what = f"profile {profile_id}"
        if up is None or not (up.items or up.problems):
            return None, f"{what}: no items arrived (QDD_FORCE_PROFILE_ITEM)"
        if len(up.counts) > 1:
            return None, f"{what}: the items disagree on the count ({sorted(up.counts)})"
        if up.problems:
            return None, f"{what}: " + "; ".join(up.problems)
        count = next(iter(up.counts))
        missing = [i for i in range(count) if i not in up.items]
        if missing:
            shown = ", ".join(str(i) for i in missing[:8]) + (" ..." if len(missing) > 8
                                                               else "")
            return None, f"{what}: {len(missing)} of {count} items missing: {shown}"
        items = [up.items[i] for i in range(count)]
        got = items_crc(items)
        if got != crc:
            return None, f"{what}: CRC {crc} given, the items' is {got}"
        try:
            return decode(items, name=str(profile_id)), ""
        except FrameError as exc:
            return None, f"{what}: {exc.message}"


class PlayedIds:
    """The id the last profile handed to the appliance was uploaded with, so telemetry
    can name the one playing (a profile the appliance loaded itself:
    LOCAL_PROFILE_ID). Written and read on the link service's thread."""

    def __init__(self) -> None:
        self._last: tuple[ForceProfile, int] | None = None

    def played(self, profile: ForceProfile, profile_id: int) -> None:
        self._last = (profile, profile_id)

    def id_of(self, profile: ForceProfile) -> int:
        last = self._last
        return last[1] if last is not None and last[0] is profile else LOCAL_PROFILE_ID


__all__ = ["MAX_UPLOADS", "PlayedIds", "ProfileUploads", "UploadCounters"]
