"""The link's replay state on disk, so that a restart forgets nothing a replay could use.

Two memories protect the appliance from a captured frame sent again: the codec's
last signing timestamp per ``(sysid, compid, link id)`` stream (a signed frame not
newer is a replay) and the command gate's answered request ids within their expiry
(a repeat gets the first ACK and does not run). Both lived in memory only, so a
signed set-force captured before a restart ran again after it. :class:`ReplayStore`
keeps them in a small JSON file (``link.replay_state_path``; by default beside the
parameter store, ``<params stem>.replay.json``:
:meth:`~qdd_appliance.config.link.LinkServiceConfig.replay_path`), written atomically
(:mod:`.atomicfile`).

The link service saves it before it hands a newly admitted command to the
appliance (so exactly-once holds across a crash), when an answer changes, and at
most once a second for signing timestamps (heartbeats). :meth:`ReplayStore.load`
never raises: an unreadable or malformed file is reported in :attr:`problems`, and
:attr:`lost` is set, upon which the service refuses every frame signed before it
started (nothing captured earlier can then be replayed).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config.atomicfile import temporaries, write_atomically
from .acks import Ack, CommandKey
from .commands import CommandGate
from .frames import MavCodec

VERSION = 1
#: Signing timestamps alone (heartbeats) are saved at most this often; a change of the
#: command memory is saved at once, and a new command before it is executed.
REPLAY_SAVE_PERIOD_S = 1.0

Streams = dict[tuple[int, int, int], int]
Remembered = list[tuple[CommandKey, float, Ack | None]]


class ReplayStateError(OSError):
    """The replay state could not be written."""


@dataclass
class Loaded:
    streams: Streams = field(default_factory=dict)
    remembered: Remembered = field(default_factory=list)


def _ints(value: Any, n: int) -> tuple[int, ...]:
    if not (isinstance(value, list) and len(value) == n
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        raise ValueError(f"not {n} whole numbers: {value!r}")
    return tuple(value)


def _ack(value: Any) -> Ack | None:
    if value is None:
        return None
    if not (isinstance(value, list) and len(value) == 7 and isinstance(value[6], str)):
        raise ValueError(f"not an ack: {value!r}")
    command, result, reason, rid, system, component = _ints(value[:6], 6)
    return Ack(command, result, reason, rid, system, component, value[6])


def _entry(value: Any) -> tuple[CommandKey, float, Ack | None]:
    if not isinstance(value, dict):
        raise ValueError(f"not an object: {value!r}")
    s, c, rid, cmd = _ints(value.get("key"), 4)
    keep = value.get("keep_until")
    if not isinstance(keep, int | float) or isinstance(keep, bool) or not math.isfinite(keep):
        raise ValueError(f"keep_until {keep!r} is not a time")
    return (s, c, rid, cmd), float(keep), _ack(value.get("ack"))


class ReplayStore:
    """The replay state file at ``path`` (see the module). Not thread-safe: the link
    service's thread uses it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.problems: list[str] = []
        self.lost = False  # the file existed but could not be read: its contents are lost

    def load(self) -> Loaded:
        self.problems, self.lost = [], False
        for stale in temporaries(self.path):
            self.problems.append(f"{stale}: left by an interrupted save; ignored")
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            if not isinstance(data, dict) or data.get("version") != VERSION:
                raise ValueError(f"not a version {VERSION} replay state")
            streams: Streams = {}
            for entry in data.get("streams", []):
                sysid, compid, link_id, ts = _ints(entry, 4)
                streams[(sysid, compid, link_id)] = ts
            remembered = [_entry(e) for e in data.get("answers", [])]
        except FileNotFoundError:
            return Loaded()
        except (OSError, UnicodeDecodeError, ValueError, TypeError) as exc:
            self.lost = True
            self.problems.append(f"{self.path}: unreadable, replay state lost: {exc}")
            return Loaded()
        return Loaded(streams, remembered)

    def save(self, streams: Streams, remembered: Remembered, *, saved_at: float) -> None:
        """Write the state; ReplayStateError if it cannot be (the old file stays)."""
        data = {
            "version": VERSION, "saved_at": saved_at,
            "streams": [[*k, ts] for k, ts in sorted(streams.items())],
            "answers": [{"key": list(key), "keep_until": keep,
                         "ack": None if ack is None else [
                             ack.command, ack.result, ack.reason, ack.request_id,
                             ack.target_system, ack.target_component, ack.text]}
                        for key, keep, ack in remembered],
        }
        try:
            write_atomically(self.path, json.dumps(data, indent=0) + "\n")
        except OSError as exc:
            raise ReplayStateError(f"cannot save the replay state to {self.path}: "
                                   f"{exc}") from exc


class ReplayKeeper:
    """Restores the gate's memory and the codec's streams from ``store`` at start, and
    saves them when they change (:meth:`keep`); ``store`` None keeps nothing."""

    def __init__(self, store: ReplayStore | None, gate: CommandGate, codec: MavCodec, *,
                 wall: Callable[[], float], say: Callable[[str], None]) -> None:
        self.store, self.gate, self.codec = store, gate, codec
        self._wall, self._say = wall, say
        self._marks = (0, 0)  # (gate.changes, codec.stream_changes) last saved
        self._saved = -math.inf
        self.saves = self.save_errors = 0

    def restore(self, signed: bool) -> None:
        if self.store is None:
            if signed:
                self._say("link: the replay state is not kept (no link.replay_state_path "
                          "or link.params_path): a restart forgets signing timestamps and "
                          "answered commands")
            return
        loaded = self.store.load()
        for problem in self.store.problems:
            self._say(f"link: replay state: {problem}")
        if self.store.lost:  # nothing signed before now can be told from a replay
            self.codec.refuse_signed_before(self._wall())
        self.codec.restore_streams(loaded.streams)
        self.gate.restore(loaded.remembered, self._wall())
        self._marks = (self.gate.changes, self.codec.stream_changes)

    def keep(self, now: float, *, urgent: bool = False) -> None:
        """Save the replay state if it changed: at once for the command memory (or
        ``urgent``), at most every REPLAY_SAVE_PERIOD_S for signing timestamps alone."""
        if self.store is None:
            return
        marks = (self.gate.changes, self.codec.stream_changes)
        if marks == self._marks:
            return
        if (not urgent and marks[0] == self._marks[0]
                and now - self._saved < REPLAY_SAVE_PERIOD_S):
            return
        self._saved = now
        wall = self._wall()
        try:
            self.store.save(self.codec.streams(), self.gate.remembered(wall), saved_at=wall)
        except ReplayStateError as exc:
            self.save_errors += 1
            self._say(f"link: {exc}")
            return
        self.saves += 1
        self._marks = marks


__all__ = ["REPLAY_SAVE_PERIOD_S", "Loaded", "ReplayKeeper", "ReplayStateError", "ReplayStore"]
