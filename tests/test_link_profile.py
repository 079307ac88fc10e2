"""Force profiles sent over the link (issue 17), end to end: QDD_FORCE_PROFILE_ITEMs and
MAV_CMD_QDD_PLAY_PROFILE from the real operator (and ``qdd cmd D profile FILE``) to the
real LinkService and an Appliance on the virtual plant (tests/linkrig.py: paced lockstep
on a thread), over zenoh on loopback. The codec itself: test_link_profile_wire.py.

One signed rig serves the module; the test that arms runs last. The secure test has a
rig of its own, behind configs/link-acl.json5.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner

from qdd_appliance.cli.link import EXIT_REFUSED, EXIT_USAGE, link_cli
from qdd_appliance.control.forceprofile import ForceProfile, Hold, Ramp
from qdd_appliance.link import profilewire as wire
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.frames import SigningConfig
from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.link.station.view import Views
from qdd_appliance.safety.states import State

from .delayproxy import free_port
from .linkrig import WAIT_S, OperatedAppliance, linked_appliance, operated_appliance
from .waiting import wait_for

KEY = bytes(range(32))
REPO = Path(__file__).resolve().parent.parent
#: 5 N (the configured setpoint), held 0.1 s, up to 7 N over 0.5 s, held 0.1 s
RAMP = ForceProfile(5.0, (Hold(0.1), Ramp(7.0, 0.5), Hold(0.1)), name="ramp")


Rig = OperatedAppliance


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    with operated_appliance(KEY, name="profiles", link_id=11) as r:
        yield r


def _untouched(rig: Rig) -> None:
    """Nothing moved: no profile, the configured setpoint, still STANDBY."""
    assert rig.app.force_profile is None and rig.app.setpoint_n == 5.0
    assert rig.app.state is State.STANDBY


def test_qdd_cmd_profile_refuses_the_unsafe_file_with_its_reasons(rig: Rig,
                                                                 tmp_path: Path) -> None:
    key = tmp_path / "link.key"
    key.write_text(KEY.hex())
    res = CliRunner().invoke(link_cli, [
        "cmd", rig.device, "profile", str(REPO / "configs/profiles/unsafe.toml"),
        "--signing-key", str(key), "--timeout", "2", "--connect", rig.endpoint])
    assert res.exit_code == EXIT_REFUSED, res.stderr
    assert "PLAY_PROFILE #" in res.stderr and "DENIED (RANGE)" in res.stderr
    assert "peaks at 18.00 N, above 14 N" in res.stderr
    assert "changes at up to 40.0 N/s" in res.stderr
    _untouched(rig)
    assert rig.service.stats().gate.refused.get("range", 0) >= 1


def _items(pid: int) -> list[wire.Item]:
    return wire.encode(RAMP, pid, target_system=1, target_component=25)


def _changed(it: wire.Item, **change: float) -> wire.Item:
    return wire.Item(**({n: getattr(it, n) for n in it.fieldnames} | change))


def test_a_malformed_upload_is_refused_naming_what_is_wrong(rig: Rig) -> None:
    cases: list[tuple[list[wire.Item], int | None, str]] = []
    sent = _items(101)
    cases.append(([*sent[:2], *sent[3:]], None, "profile 101: 1 of 4 items missing: 2"))
    sent = _items(102)
    crc = wire.items_crc(sent)
    cases.append((sent, crc ^ 0x5A5A, f"profile 102: CRC {crc ^ 0x5A5A} given, the "
                                      f"items' is {crc}"))
    sent = _items(103)
    cases.append(([*sent[:2], _changed(sent[2], kind=9), sent[3]], None,
                  "profile 103: item 2: unknown segment kind 9 (known: 2 HOLD, 3 RAMP, "
                  "4 STEP, 5 SINE, 6 BREATHING)"))
    sent = _items(104)
    cases.append(([*sent[:2], _changed(sent[2], param1=math.nan), sent[3]], None,
                  "profile 104: item 2 (RAMP): param1 (to_n) is not finite: nan"))
    for items, crc_given, why in cases:
        pid = items[0].profile_id
        crc = wire.items_crc(items) if crc_given is None else crc_given
        res = rig.op.upload_profile(rig.device, items, pid, crc, timeout=2.0)
        assert (res.result, res.reason) == (mav2.MAV_RESULT_DENIED,
                                            mav2.QDD_CMD_REASON_RANGE), res.describe()
        assert res.text == f"PLAY_PROFILE #{res.request_id} refused: {why}"
    _untouched(rig)
    assert rig.service.stats().profiles.refused == 4  # type: ignore[union-attr]


def test_a_time_tagged_play_waits_for_its_time_then_loads(rig: Rig) -> None:
    queued = rig.service.stats().gate.queued
    res = rig.op.send_profile(rig.device, RAMP, timeout=2.0, not_before=time.time() + 0.2)
    assert res.accepted and res.in_progress, res.describe()  # held, then run
    assert rig.service.stats().gate.queued == queued + 1
    player = rig.app.force_profile  # loaded in STANDBY: it starts at contact
    assert player is not None and player.profile.name == str(res.profile_id)
    assert player.profile.duration_s == pytest.approx(RAMP.duration_s)  # float32 on the wire
    assert rig.op.send_command(rig.device, "stop-profile", timeout=2.0).accepted
    _untouched(rig)


def _state(rig: Rig) -> dict[str, object]:
    replies = [r.ok for r in rig.op.session.get(f"qdd/{rig.device}/state", timeout=WAIT_S)
               if r.ok is not None]
    doc: dict[str, object] = json.loads(replies[0].payload.to_string())
    return doc


@dataclass
class Watched:
    profile_id: int
    seen: list[mav2.MAVLink_qdd_probe_state_message]  # those that show the profile
    lines: list[str]  # qdd monitor's lines on the ramp


def _play_and_watch(rig: Rig) -> Watched:
    """Play RAMP and watch it (as qdd monitor would) until it has ended."""
    seen: list[mav2.MAVLink_qdd_probe_state_message] = []
    views, lines = Views(), []
    with rig.op.monitor([rig.device], history=False) as mon:
        res = rig.op.send_profile(rig.device, RAMP, timeout=2.0)
        assert res.accepted, res.describe()
        while not seen or seen[-1].profile_segment != len(RAMP.segments):
            r = mon.get(WAIT_S)
            assert r is not None, "the probe state stopped"
            view = views.update(r)
            if isinstance(r.msg, mav2.MAVLink_qdd_probe_state_message) \
                    and r.msg.profile_segment != wire.NO_SEGMENT:
                seen.append(r.msg)
                if r.msg.profile_segment == 1:
                    lines.append(view.line())
    return Watched(res.profile_id, seen, lines)


def test_a_ramp_sent_over_the_link_moves_the_setpoint_along_the_ramp(rig: Rig) -> None:
    assert rig.op.send_command(rig.device, "arm", timeout=2.0).accepted
    wait_for(lambda: rig.app.state is State.IN_CONTACT, WAIT_S, "contact")
    watched = _play_and_watch(rig)
    pid, seen = watched.profile_id, watched.seen
    assert {m.profile_id for m in seen} == {pid} and 1 <= pid <= wire.MAX_PROFILE_ID
    ramp = [m for m in seen if m.profile_segment == 1]
    assert len(ramp) >= 10  # the 0.5 s ramp at 100 Hz (QDD_PROBE_STATE's rate)
    for m in ramp:  # on the ramp, exactly: 5 N + 4 N/s x the time into it
        assert m.force_setpoint == pytest.approx(5.0 + 4.0 * m.profile_time, abs=2e-3)
    assert [m.profile_segment for m in seen] == sorted(m.profile_segment for m in seen)
    assert {m.profile_segment for m in seen} >= {1, 2, 3}
    assert seen[-1].force_setpoint == pytest.approx(7.0) and rig.app.setpoint_n == 7.0
    assert all(f"  profile {pid} segment 1 +" in line for line in watched.lines)
    doc = _state(rig)["profile"]
    assert isinstance(doc, dict) and doc["segment"] == 3 and doc["segments"] == 3
    assert doc["id"] == pid and doc["name"] == str(pid)
    assert doc["duration_s"] == 0.7
    stop = rig.op.send_command(rig.device, "stop-profile", timeout=2.0)
    assert stop.accepted, stop.describe()
    assert rig.app.force_profile is None and _state(rig)["profile"] is None
    assert rig.app.state is State.IN_CONTACT and rig.app.setpoint_n == 7.0


# -- secure: signing and the ACL's observer ---------------------------------------------

def test_in_the_secure_config_an_unsigned_or_observers_profile_never_arrives(
        tmp_path: Path) -> None:
    users = tmp_path / "link-users"
    users.write_text("alice:wonderland\ncarol:lookonly\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    link = LinkConfig(device="ward-prof", listen=(endpoint,), auth_dictionary_file=str(users),
                      access_control_file=str(REPO / "configs/link-acl.json5"))

    def login(user: str, password: str) -> LinkConfig:
        return LinkConfig(connect=(endpoint,), user=user, password=password)

    signing = SigningConfig(KEY, link_id=12)
    with linked_appliance(link=link, signing_key=KEY) as la:
        with Operator(login("carol", "lookonly"), name="carol", passive=True,
                      signing=signing) as carol:  # an observer, with the right key even
            res = carol.send_profile("ward-prof", RAMP, timeout=0.2, retries=0)
        assert res.result is None  # dropped by zenoh: nothing arrived
        s = la.service.stats()
        assert s.gate.received == 0 and s.profiles is not None and s.profiles.items == 0
        with Operator(login("alice", "wonderland"), name="alice", passive=True) as unsigned:
            res = unsigned.send_profile("ward-prof", RAMP, timeout=0.2, retries=0)
        assert res.result is None
        wait_for(lambda: la.service.stats().codec.unsigned >= len(RAMP.segments) + 2,
                 WAIT_S, "every item and the PLAY refused unsigned")
        s = la.service.stats()
        assert s.gate.received == 0 and s.profiles is not None and s.profiles.items == 0
        assert la.app.force_profile is None
        with Operator(login("alice", "wonderland"), name="alice", passive=True,
                      signing=signing) as alice:
            res = alice.send_profile("ward-prof", RAMP, timeout=2.0)
        assert res.accepted, res.describe()  # loaded in STANDBY: it waits for contact
        assert la.app.force_profile is not None and la.app.state is State.STANDBY


def test_qdd_cmd_profile_refuses_a_bad_file_before_any_io(tmp_path: Path) -> None:
    long_csv = tmp_path / "long.csv"
    long_csv.write_text("t_s,force_n\n" + "".join(f"{t},5\n" for t in range(40)))
    bad = tmp_path / "bad.toml"
    bad.write_text("start_n = 5.0\n[[segment]]\nhold_s = -1.0\n")
    for args, why in ((["profile"], "profile needs a FILE"),
                      (["profile", str(long_csv)], "39 segments; the link carries at most 32"),
                      (["profile", str(bad)], "segment[0].hold_s: must be positive"),
                      (["stop-profile", "x"], "stop-profile takes no value")):
        res = CliRunner().invoke(link_cli, ["cmd", "nowhere", *args,
                                            "--connect", "tcp/127.0.0.1:1"])
        assert res.exit_code == EXIT_USAGE and why in res.stderr, (args, res.stderr)
