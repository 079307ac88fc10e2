"""Force profiles on the wire (issue 17), pure: the QDD_FORCE_PROFILE_ITEM codec and its
CRC, the upload's assembly and what it refuses, the PLAY command's step, and the
profile's progress as telemetry reports it. Through the link: test_link_profile.py."""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.config.profilefile import load_profile_file
from qdd_appliance.control.forceprofile import (
    Breathing,
    ForceProfile,
    Hold,
    Ramp,
    Segment,
    Sine,
    Step,
)
from qdd_appliance.errors import FrameError
from qdd_appliance.link import profilewire as wire
from qdd_appliance.link.builders import command_long
from qdd_appliance.link.dialect import qdd, regenerate
from qdd_appliance.link.frames import MavCodec
from qdd_appliance.link.profileupload import MAX_UPLOADS, PlayedIds, ProfileUploads
from qdd_appliance.link.steps import Step as GateStep
from qdd_appliance.link.steps import classify_refusal, command_kind, steps_for
from qdd_appliance.link.telemetry import profile_progress

US, OP = (1, 25), (255, 190)
RAMP = ForceProfile(5.0, (Hold(0.5), Ramp(7.0, 1.0), Step(5.5, 4.0)), name="r")


def f32(v: float) -> float:
    result: float = struct.unpack("<f", struct.pack("<f", v))[0]
    return result


def on_the_wire(items: list[wire.Item]) -> list[wire.Item]:
    """The items as the appliance receives them: packed by the operator, parsed."""
    tx, rx = MavCodec(*OP), MavCodec(*US)
    out = [m for it in items for m in rx.parse(tx.pack(it))]
    assert all(isinstance(m, wire.Item) for m in out)
    return out  # type: ignore[return-value]


def items(profile: ForceProfile = RAMP, pid: int = 7) -> list[wire.Item]:
    return on_the_wire(wire.encode(profile, pid, target_system=US[0], target_component=US[1]))


pos = st.floats(0.125, 100.0, width=32)
force = st.floats(0.5, 30.0, width=32)
segment = st.one_of(
    st.builds(Hold, pos), st.builds(Ramp, force, pos), st.builds(Step, force, pos),
    st.builds(Sine, st.floats(-5.0, 5.0, width=32), pos, pos),
    st.builds(Breathing, force, st.floats(-360.0, 360.0, width=32),
              st.floats(1.0, 359.0, width=32), pos))


@settings(max_examples=40, deadline=None)
@given(force, st.lists(segment, min_size=1, max_size=wire.MAX_SEGMENTS),
       st.integers(1, wire.MAX_PROFILE_ID))
def test_a_profile_survives_the_wire(start: float, segs: list[Segment], pid: int) -> None:
    sent = ForceProfile(start, tuple(segs))
    got = items(sent, pid)
    assert [it.index for it in got] == list(range(len(segs) + 1))
    assert {(it.profile_id, it.count) for it in got} == {(pid, len(segs) + 1)}
    back = wire.decode(got)
    assert back.start_n == f32(start)
    assert back.segments == tuple(
        type(s)(*(f32(getattr(s, f.name)) for f in fields(s))) for s in segs)
    # the CRC is the same computed on either side of the wire
    assert wire.items_crc(got) == wire.items_crc(
        wire.encode(sent, pid, target_system=1, target_component=25))


def test_the_dialect_documents_the_crc_layout_and_the_limits() -> None:
    header = regenerate.DIALECT_XML.read_text(encoding="utf-8").split("-->")[0]
    flat = " ".join(header.split())
    assert f"each as the {wire.CRC_LAYOUT.size} bytes little-endian uint16 profile_id" in flat
    assert f"at most {wire.MAX_SEGMENTS} (count at most {wire.MAX_ITEMS})" in flat
    assert f"at most {MAX_UPLOADS} profiles" in flat


def test_the_crc_covers_every_field_of_every_item() -> None:
    base = items()
    crc = wire.items_crc(base)
    for i in range(len(base)):
        for name in ("profile_id", "index", "count", "kind", "param1", "param2", "param3",
                     "param4"):
            changed = list(base)
            it = base[i]
            values = {n: getattr(it, n) for n in it.fieldnames}
            values[name] = values[name] + 1
            changed[i] = wire.Item(**values)
            assert wire.items_crc(changed) != crc, (i, name)
    assert wire.items_crc(base[::-1]) != crc  # the order too


def test_a_csv_profile_is_a_chain_of_ramps_on_the_wire(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("t_s,force_n\n0,4\n1,6\n3,6\n4,5\n")
    got = items(load_profile_file(path))
    assert [it.kind for it in got] == [qdd.QDD_PROFILE_ITEM_START] + \
        [qdd.QDD_PROFILE_ITEM_RAMP] * 3
    assert wire.decode(got).at(2.0) == 6.0


def test_encode_refuses_what_the_wire_cannot_carry() -> None:
    many = ForceProfile(5.0, (Hold(1.0),) * (wire.MAX_SEGMENTS + 1))
    with pytest.raises(FrameError, match=r"33 segments; the link carries 1\.\.32"):
        wire.encode(many, 1, target_system=1, target_component=25)
    for pid in (0, 65535):
        with pytest.raises(FrameError, match="profile id"):
            wire.encode(RAMP, pid, target_system=1, target_component=25)


def _with(base: list[wire.Item], i: int, **change: float) -> list[wire.Item]:
    """``base`` with item ``i`` changed (and sent again: from the operator)."""
    values = {n: getattr(base[i], n) for n in base[i].fieldnames} | change
    return [*base[:i], *on_the_wire([wire.Item(**values)]), *base[i + 1:]]


@pytest.mark.parametrize(("i", "change", "why"), [
    (2, {"kind": 9}, "item 2: unknown segment kind 9"),
    (2, {"param2": math.nan}, r"item 2 \(RAMP\): param2 \(duration_s\) is not finite"),
    (1, {"param1": math.inf}, r"item 1 \(HOLD\): param1 \(duration_s\) is not finite"),
    (1, {"param2": 3.0}, r"item 1 \(HOLD\): param2 is unused and must be 0"),
    (3, {"param2": 0.0}, r"item 3 \(STEP\): param2 \(rate_n_s\) must be positive"),
    (0, {"kind": qdd.QDD_PROFILE_ITEM_HOLD}, "item 0 is HOLD, not START"),
    (0, {"param1": -1.0}, r"item 0 \(START\): param1 \(the start force\) must be a positive"),
    (2, {"kind": qdd.QDD_PROFILE_ITEM_START}, "item 2: START is item 0 only"),
])
def test_decode_names_the_item_and_what_is_wrong(i: int, change: dict[str, float],
                                                  why: str) -> None:
    with pytest.raises(FrameError, match=why):
        wire.decode(_with(items(), i, **change))


def _upload(msgs: list[wire.Item], uploads: ProfileUploads | None = None) -> ProfileUploads:
    uploads = ProfileUploads(*US) if uploads is None else uploads
    for m in msgs:
        uploads.item(m)
    return uploads


def test_an_upload_assembles_in_any_order_and_is_used_up_by_its_play() -> None:
    sent = items()
    up = _upload([*sent[::-1], sent[1]])  # reversed, and one identical re-send
    profile, why = up.take(OP, 7, wire.items_crc(sent))
    assert why == "" and profile is not None and profile.name == "7"
    assert profile.segments == RAMP.segments and len(up) == 0
    assert up.take(OP, 7, wire.items_crc(sent)) == (
        None, "profile 7: no items arrived (QDD_FORCE_PROFILE_ITEM)")
    assert (up.counters.items, up.counters.played, up.counters.refused) == (5, 1, 1)


@pytest.mark.parametrize(("tamper", "why"), [
    (lambda s: s[:2] + s[3:], "profile 7: 1 of 4 items missing: 2"),
    (lambda s: [*s, _with(s, 2, param1=7.5)[2]], "item 2 arrived twice, with different "
                                                   "contents"),
    (lambda s: [*s, *_with(s, 0, count=5)[:1]], r"the items disagree on the count \(\[4, 5\]\)"),
    (lambda s: [*s, _with(s, 3, index=4)[3]], "item 4 is beyond the count 4"),
    (lambda s: [_with(s, i, count=40)[i] for i in range(4)], "count 40: a profile has 2..33"),
])
def test_an_incomplete_or_inconsistent_upload_is_refused_naming_it(
        tamper: Callable[[list[wire.Item]], list[wire.Item]], why: str) -> None:
    sent = items()
    profile, reason = _upload(tamper(sent)).take(OP, 7, wire.items_crc(sent))
    assert profile is None
    assert re.search(why, reason), reason


def test_a_wrong_crc_or_another_sender_finds_no_profile() -> None:
    sent = items()
    crc = wire.items_crc(sent)
    assert _upload(sent).take(OP, 7, crc ^ 1) == (
        None, f"profile 7: CRC {crc ^ 1} given, the items' is {crc}")
    assert _upload(sent).take((255, 191), 7, crc)[1].endswith("no items arrived "
                                                             "(QDD_FORCE_PROFILE_ITEM)")
    other = ProfileUploads(2, 25)
    assert not other.item(sent[0]) and other.counters.not_for_us == 1


def test_uploads_are_bounded_the_oldest_forgotten_first() -> None:
    up = ProfileUploads(*US)
    for pid in range(1, MAX_UPLOADS + 3):
        _upload(items(pid=pid), up)
    assert len(up) == MAX_UPLOADS and up.counters.forgotten == 2
    assert up.take(OP, 1, 0)[1].endswith("no items arrived (QDD_FORCE_PROFILE_ITEM)")
    last = items(pid=MAX_UPLOADS + 2)
    assert up.take(OP, MAX_UPLOADS + 2, wire.items_crc(last))[0] is not None


def _play(p1: float, p2: float) -> tuple[tuple[object, ...], str]:
    return steps_for(command_long(qdd.MAV_CMD_QDD_PLAY_PROFILE, target_system=1,
                                  target_component=25, expires_at=2e9, params=(p1, p2)))


def test_play_needs_a_whole_id_and_crc_and_shares_a_kind_with_stop() -> None:
    (step,), why = _play(7, 1234)
    assert why == "" and step.command == "profile" and step.value == 7  # type: ignore[attr-defined]
    assert _play(0, 1)[1] == "profile id 0 is not a whole number in 1..65534"
    assert _play(2.5, 1)[1] == "profile id 2.5 is not a whole number in 1..65534"
    assert _play(3, math.nan)[1] == "CRC nan is not a whole number in 0..65535"
    assert command_kind(qdd.MAV_CMD_QDD_STOP_PROFILE) == qdd.MAV_CMD_QDD_PLAY_PROFILE
    # the appliance's refusals: its bounds are RANGE, its state is STATE
    play = GateStep("profile", 7)
    assert classify_refusal(play, "profile 7 refused: peaks at 18.00 N") == (
        qdd.MAV_RESULT_DENIED, qdd.QDD_CMD_REASON_RANGE)
    assert classify_refusal(play, "a profile needs STANDBY, ARMED or IN_CONTACT, "
                                  "appliance is FAULT") == (qdd.MAV_RESULT_DENIED,
                                                            qdd.QDD_CMD_REASON_STATE)


class _Player:
    def __init__(self, profile: ForceProfile, t0: float) -> None:
        self.profile, self.t0 = profile, t0


def test_progress_is_the_segment_and_the_time_into_it() -> None:
    ids = PlayedIds()
    assert profile_progress(None, 3.0, ids.id_of) == (0, wire.NO_SEGMENT, pytest.approx(
        math.nan, nan_ok=True))
    waiting = profile_progress(_Player(RAMP, math.nan), 3.0, ids.id_of)
    assert waiting[:2] == (wire.LOCAL_PROFILE_ID, 0) and math.isnan(waiting[2])
    ids.played(RAMP, 42)
    assert profile_progress(_Player(RAMP, 10.0), 10.25, ids.id_of) == (42, 0, 0.25)
    assert profile_progress(_Player(RAMP, 10.0), 11.0, ids.id_of) == (42, 1, 0.5)
    # the step: 7 N to 5.5 N at 4 N/s lasts 0.375 s, from 1.5 s
    assert profile_progress(_Player(RAMP, 10.0), 11.625, ids.id_of) == (42, 2, 0.125)
    assert profile_progress(_Player(RAMP, 10.0), 12.875, ids.id_of) == (42, 3, 1.0)
    other = ForceProfile(5.0, (Hold(1.0),))
    assert profile_progress(_Player(other, 0.0), 0.5, ids.id_of)[0] == wire.LOCAL_PROFILE_ID
