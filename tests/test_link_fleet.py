"""A fleet on one console (issue 16): three appliances on the virtual plant, each its own
device name and MAVLink system id, behind one zenoh router (eclipse-zenoh's router mode,
on 127.0.0.1); ``qdd fleet --json`` lists all three, and a command to one changes only
that one. With configs/link-acl.json5 an observer's login watches and queries, and its
commands never arrive; an operator's do."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from click.testing import CliRunner

from qdd_appliance.cli.link import EXIT_OK, link_cli
from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.operator import Operator

from .delayproxy import free_port
from .linkrig import WAIT_S, LinkedAppliance, linked_appliance

ACL_EXAMPLE = Path(__file__).resolve().parent.parent / "configs" / "link-acl.json5"

DEVICES = ("ward-a", "ward-b", "ward-c")


@pytest.fixture
def fleet() -> Iterator[tuple[str, dict[str, LinkedAppliance]]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf), contextlib.ExitStack() as stack:
        rigs = {d: stack.enter_context(linked_appliance(
                    link=LinkConfig(device=d, mode="client", connect=(endpoint,)),
                    system_id=i + 1)) for i, d in enumerate(DEVICES)}
        yield endpoint, rigs


def test_qdd_fleet_lists_three_appliances_and_a_command_reaches_only_its_own(
        fleet: tuple[str, dict[str, LinkedAppliance]]) -> None:
    endpoint, rigs = fleet
    res = CliRunner().invoke(link_cli, ["fleet", "--json", "--connect", endpoint,
                                        "--wait", "20"])
    assert res.exit_code == EXIT_OK, res.stderr
    entries = json.loads(res.stdout)
    assert [e["device"] for e in entries] == list(DEVICES)
    assert all(e["present"] and e["complete"] for e in entries), entries
    assert {e["state"] for e in entries} == {"STANDBY"}
    assert all(e["setpoint_n"] == 5.0 and e["link_ok"] is True for e in entries), entries
    with Operator(LinkConfig(mode="client", connect=(endpoint,)), name="nurse") as op:
        done = op.send_command("ward-b", "set-force", 7.0, timeout=5.0)
        assert done.accepted, done.describe()
    assert {d: r.app.setpoint_n for d, r in rigs.items()} == {
        "ward-a": 5.0, "ward-b": 7.0, "ward-c": 5.0}
    assert [r.service.stats().gate.executed for r in rigs.values()] == [0, 1, 0]


def test_the_acl_lets_an_observer_watch_and_query_but_not_command(tmp_path: Path) -> None:
    users = tmp_path / "link-users"
    users.write_text("alice:wonderland\ncarol:lookonly\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    link = LinkConfig(device="ward-acl", listen=(endpoint,), auth_dictionary_file=str(users),
                      access_control_file=str(ACL_EXAMPLE))
    with linked_appliance(link=link) as rig:
        def login(user: str, password: str) -> LinkConfig:
            return LinkConfig(connect=(endpoint,), user=user, password=password)

        with Operator(login("carol", "lookonly"), name="carol", passive=True) as watcher:
            doc = [r.ok for r in watcher.session.get("qdd/ward-acl/state", timeout=WAIT_S)
                   if r.ok is not None]
            assert len(doc) == 1 and json.loads(doc[0].payload.to_string())["state"]
            with watcher.monitor(["ward-acl"]) as mon:
                got = mon.get(WAIT_S)
                while got is not None and got.name != "HEARTBEAT":
                    got = mon.get(WAIT_S)
                assert got is not None, "the observer sees no telemetry"
            refused = watcher.send_command("ward-acl", "set-force", 9.0, timeout=0.5,
                                           retries=1)
        assert refused.result is None  # dropped by the ACL: it never arrived
        assert rig.service.stats().gate.received == 0 and rig.app.setpoint_n == 5.0
        with Operator(login("alice", "wonderland"), name="alice") as op:
            assert op.send_command("ward-acl", "set-force", 7.0, timeout=5.0).accepted
        assert rig.app.setpoint_n == 7.0
