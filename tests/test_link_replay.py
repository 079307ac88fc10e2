"""Signatures bound to the device, and replay memory that survives a restart (issue 15).

On loopback with real appliances: a command the real operator signed for another
device (``bed-2``) is a bad signature here; a signed set-force captured on the wire
and sent again after the appliance restarted is refused as a replay; without signing,
the same copy after a restart gets its first ACK again and does not run. And the
replay state file itself: what a crash mid-command leaves, and a corrupt file.
"""

from __future__ import annotations

import json
import math
import queue
import time
from pathlib import Path
from typing import Any

import pytest

from qdd_appliance.config.link import LinkServiceConfig
from qdd_appliance.link import keys
from qdd_appliance.link.builders import command_long
from qdd_appliance.link.commands import CommandGate
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import MavCodec, SigningConfig
from qdd_appliance.link.replay import ReplayStore
from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.operator import Operator as RealOperator

from .servicehelp import (
    KEY,
    US,
    Rig,
    RigFactory,
    make_rig_fixture,  # noqa: F401 (the make_rig fixture)
)

WAIT_S = 10.0


@pytest.fixture
def rigs(request: pytest.FixtureRequest) -> RigFactory:
    factory: RigFactory = request.getfixturevalue("make_rig")
    return factory


def _capture_command(endpoint: str, device: str, *, answered: bool) -> bytes:
    """The frame the real operator (``qdd cmd``'s) puts on ``qdd/<device>/cmd`` for
    ``set-force 6``, signed with the shared key, captured by a tap in its session."""
    got: queue.Queue[bytes] = queue.Queue()
    with RealOperator(LinkConfig(connect=(endpoint,)), name="victim", passive=True,
                      signing=SigningConfig(KEY, link_id=7)) as op:
        tap = op.session.declare_subscriber(keys.device_keys(device).cmd,
                                            lambda s: got.put(s.payload.to_bytes()))
        res = op.send_command(device, "set-force", 6.0, retries=0,
                              timeout=WAIT_S if answered else 0.5)
        assert res.accepted == answered, res.describe()
        tap.undeclare()
    return got.get(timeout=WAIT_S)


def _no_ack(rig: Rig, mark: int) -> None:
    with pytest.raises(AssertionError, match="timed out"):
        rig.operator.wait_for(lambda k, m: m.get_type() == "COMMAND_ACK", start=mark,
                              timeout=1.0)


def _restart(rigs: RigFactory, old: Rig, **changes: object) -> Rig:
    """``old`` stops (its service closes); a new appliance and service for the same
    device, with the same parameter and replay files, start."""
    old.running.end()
    old.service.close()
    return rigs(device=old.service.link.device, **changes)


def test_a_command_signed_for_another_device_is_refused(rigs: RigFactory) -> None:
    rig = rigs()
    frame = _capture_command(rig.service.link.listen[0], "bed-2", answered=False)
    mark = rig.operator.mark()
    rig.operator.pub.put(frame)  # onto this device's cmd key
    _no_ack(rig, mark)
    s = rig.service.stats()
    assert s.codec.bad_signature >= 1 and s.gate.executed == 0
    assert rig.app.setpoint_n != 6.0


def test_a_signed_command_replayed_after_a_restart_is_refused(rigs: RigFactory) -> None:
    first = rigs()
    device = first.service.link.device
    frame = _capture_command(first.service.link.listen[0], device, answered=True)
    assert first.app.setpoint_n == 6.0
    state = first.service.replay
    assert state is not None and state.path == first.params_path.with_name(
        f"{device}.replay.json")
    saved = json.loads(state.path.read_text())  # the answered command, and its stream
    assert [e["ack"][1] for e in saved["answers"]] == [qdd.MAV_RESULT_ACCEPTED]
    assert 7 in [s[2] for s in saved["streams"]]  # the victim signed on link id 7
    second = _restart(rigs, first)
    assert second.app.setpoint_n != 6.0
    mark = second.operator.mark()
    second.operator.pub.put(frame)
    _no_ack(second, mark)
    s = second.service.stats()
    assert s.codec.replayed >= 1 and s.gate.executed == 0
    assert second.app.setpoint_n != 6.0


def test_unsigned_a_repeat_after_a_restart_gets_its_first_ack_and_does_not_run(
        rigs: RigFactory) -> None:
    first = rigs(signing_key=None)
    op = first.operator
    plain = MavCodec(255, 190)
    mark = op.send(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=81, codec=plain)
    assert op.ack(qdd.MAV_CMD_QDD_SET_FORCE, 81, start=mark).result == \
        qdd.MAV_RESULT_ACCEPTED
    second = _restart(rigs, first, signing_key=None)
    mark = second.operator.send(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=81, codec=plain)
    again = second.operator.ack(qdd.MAV_CMD_QDD_SET_FORCE, 81, start=mark)
    assert again.result == qdd.MAV_RESULT_ACCEPTED
    g = second.service.stats().gate
    assert (g.executed, g.reacked) == (0, 1)
    assert second.app.setpoint_n != 6.0


def test_a_command_running_at_a_crash_is_failed_never_run_again(tmp_path: Path) -> None:
    now = time.time()
    gate = CommandGate(*US)
    msg = command_long(qdd.MAV_CMD_QDD_ARM, target_system=US[0], target_component=US[1],
                       expires_at=now + 30, request_id=5)
    MavCodec(255, 190).pack(msg)  # sets the sender ids pymavlink reads
    decision = gate.receive(msg, now)
    assert decision is not None and decision.step is not None  # admitted, not answered
    store = ReplayStore(tmp_path / "r.json")
    store.save({(255, 190, 7): 123}, gate.remembered(now), saved_at=now)
    loaded = ReplayStore(tmp_path / "r.json").load()
    assert loaded.streams == {(255, 190, 7): 123}
    restarted = CommandGate(*US)
    restarted.restore(loaded.remembered, now)
    again = restarted.receive(msg, now + 1)
    assert again is not None and again.ack is not None and again.step is None
    assert again.ack.result == qdd.MAV_RESULT_FAILED and "restarted" in again.ack.text


def test_a_corrupt_replay_state_refuses_everything_signed_before_the_start(
        tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    path.write_text("{not json")
    store = ReplayStore(path)
    assert store.load().streams == {} and store.lost and store.problems
    key = SigningConfig(KEY).for_device("qdd", 1)
    clock = [1_800_000_000.0]
    sender = MavCodec(255, 190, signing=key, clock=lambda: clock[0])
    old = sender.pack(qdd.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    rx = MavCodec(*US, signing=key, clock=lambda: clock[0] + 1)
    rx.refuse_signed_before(clock[0] + 0.5)  # what the service does on a lost state
    assert rx.parse(old) == [] and rx.counters.replayed == 1
    clock[0] += 2
    assert len(rx.parse(sender.pack(qdd.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))) == 1


def test_the_replay_state_path_defaults_beside_the_parameters() -> None:
    assert LinkServiceConfig().replay_path() is None
    assert LinkServiceConfig(params_path="/var/lib/q/params.toml").replay_path() == \
        "/var/lib/q/params.replay.json"
    assert LinkServiceConfig(params_path="/a/p.toml",
                             replay_state_path="/b/r.json").replay_path() == "/b/r.json"


def test_a_command_is_in_the_replay_state_before_the_appliance_runs_it(
        rigs: RigFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Exactly once across a crash: the request id is on disk when the loop gets it."""
    rig = rigs()
    store = rig.service.replay
    assert store is not None
    on_disk: list[list[int]] = []
    submit = rig.app.submit

    def spy(command: str, value: float = math.nan, **kw: Any) -> Any:
        on_disk.extend(e["key"] for e in json.loads(store.path.read_text())["answers"])
        return submit(command, value, **kw)

    monkeypatch.setattr(rig.app, "submit", spy)
    mark = rig.operator.send(qdd.MAV_CMD_QDD_SET_FORCE, (6.0,), rid=91)
    assert rig.operator.ack(qdd.MAV_CMD_QDD_SET_FORCE, 91, start=mark).result == \
        qdd.MAV_RESULT_ACCEPTED
    assert [255, 190, 91, qdd.MAV_CMD_QDD_SET_FORCE] in on_disk
