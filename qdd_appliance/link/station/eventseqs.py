"""Which of a device's events a monitor has delivered: :class:`EventSeqs`, pure.

QDD_EVENT ``seq`` counts from 1 per appliance run. A seq delivered once is a
duplicate the next time (the same event comes live, from the publisher's history and
from the event log); a seq more than one above the highest delivered is a gap, to be
filled from the appliance's event log. ``since`` (per device) marks what the caller
already has (a number: the same for every device): events at or below it are not
delivered again. An event with seq 1 from
BOOT is a new run of the appliance: the device's record starts over.
"""

from __future__ import annotations

from collections.abc import Mapping

#: Seqs remembered per device, for duplicates; older ones count as delivered.
KEEP = 4096


class EventSeqs:
    def __init__(self, since: Mapping[str, int] | int | None = None) -> None:
        self._default = since if isinstance(since, int) else 0
        self._floor = {} if since is None or isinstance(since, int) else dict(since)
        self._high: dict[str, int] = dict(self._floor)
        self._seen: dict[str, set[int]] = {}

    def high(self, device: str) -> int:
        """The highest seq delivered (or given as ``since``) for ``device``; 0 for none."""
        return self._high.get(device, self._default)

    def is_gap(self, device: str, seq: int) -> bool:
        """True if ``seq`` is beyond the next one expected (events in between missed)."""
        return seq > self.high(device) + 1

    def restart(self, device: str) -> None:
        """The appliance started over (its seq counts from 1 again)."""
        self._floor[device] = self._high[device] = 0
        self._seen.pop(device, None)

    def deliver(self, device: str, seq: int) -> bool:
        """Record ``seq``; False if it was delivered before (or is at or below since)."""
        seen = self._seen.setdefault(device, set())
        if seq <= self._floor.get(device, self._default) or seq in seen:
            return False
        seen.add(seq)
        if len(seen) > KEEP:  # forget the oldest: they count as delivered from now on
            drop = sorted(seen)[: len(seen) - KEEP]
            seen.difference_update(drop)
            self._floor[device] = max(self._floor.get(device, self._default), drop[-1])
        self._high[device] = max(self.high(device), seq)
        return True


__all__ = ["KEEP", "EventSeqs"]
