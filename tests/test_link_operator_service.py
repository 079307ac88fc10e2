"""The operator client and ``qdd cmd / param / monitor`` end to end against the real
LinkService and an Appliance on the virtual plant, over zenoh on loopback.

One rig (tests/linkrig.py: the appliance in paced lockstep on a thread) serves the
whole module; the test that arms runs last.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from qdd_appliance.appliance.core import Appliance
from qdd_appliance.cli.link import EXIT_OK, EXIT_REFUSED, link_cli
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.frames import SigningConfig
from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.monitor import Received
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.link.station.requests import float32
from qdd_appliance.safety.states import State

from .linkrig import WAIT_S, OperatedAppliance, operated_appliance

KEY = bytes(range(32))


Rig = OperatedAppliance


@pytest.fixture(scope="module")
def rig() -> Iterator[Rig]:
    with operated_appliance(KEY, name="e2e", link_id=9) as r:
        yield r


def _heartbeat(rig: Rig, state: int) -> Received:
    with rig.op.monitor([rig.device]) as mon:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            r = mon.get(0.1)
            if r is not None and isinstance(r.msg, mav2.MAVLink_heartbeat_message) \
                    and r.msg.custom_mode == state:
                return r
    raise AssertionError(f"no HEARTBEAT in state {state}")


def _cli(rig: Rig, *args: str) -> tuple[int, str, str]:
    res = CliRunner().invoke(link_cli, [*args, "--connect", rig.endpoint])
    return res.exit_code, res.stdout, res.stderr


def test_monitor_and_qdd_monitor_see_the_standby_appliance(rig: Rig) -> None:
    hb = _heartbeat(rig, mav2.QDD_STATE_STANDBY).msg
    assert isinstance(hb, mav2.MAVLink_heartbeat_message)
    assert hb.system_status == mav2.MAV_STATE_STANDBY
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 25)
    code, out, err = _cli(rig, "monitor", "--once", "--device", rig.device)
    assert code == EXIT_OK, err
    assert out.startswith(rig.device) and "STANDBY" in out and "safe" in out


def test_parameters_list_get_set_and_a_refusal(rig: Rig) -> None:
    names = [p.name for p in rig.op.param_list(rig.device)]
    assert "CTL_FORCE" in names and "SAF_FORCE_LIM" in names
    limit = rig.op.param_get(rig.device, "SAF_FORCE_LIM")
    refused = rig.op.param_set(rig.device, "SAF_FORCE_LIM", 50.0)
    assert not refused.accepted and refused.value == limit.value and refused.text
    force = rig.op.param_set(rig.device, "CTL_FORCE", 4.5)
    assert force.accepted and force.value == float32(4.5)
    assert rig.app.setpoint_n == pytest.approx(4.5)


def test_a_refused_command_and_a_repeated_request_id(rig: Rig) -> None:
    res = rig.op.send_command(rig.device, "set-force", 500, timeout=2.0)
    assert res.result == mav2.MAV_RESULT_DENIED and res.reason == mav2.QDD_CMD_REASON_RANGE
    assert f"#{res.request_id}" in res.text and "refused" in res.text
    with Operator(LinkConfig(connect=(rig.endpoint,)), name="dup", passive=True,
                  signing=SigningConfig(KEY, link_id=10), request_ids=lambda: 4242) as dup:
        first = dup.send_command(rig.device, "set-force", 6.0, timeout=2.0)
        again = dup.send_command(rig.device, "set-force", 7.0, timeout=2.0)  # same id
    assert first.accepted and again.accepted and again.request_id == 4242
    assert rig.app.setpoint_n == 6.0  # the repeat was answered, not executed


def _verdict_reason(app: Appliance, command: str, value: float) -> str:
    """The appliance's own reason for refusing ``command`` (asked in-process)."""
    got: list[str] = []
    done = threading.Event()
    app.submit(command, value, reply=lambda v: (got.append(v.reason), done.set()))
    assert done.wait(WAIT_S)
    return got[0]


def test_a_long_refusal_reason_arrives_whole(rig: Rig, tmp_path: Path) -> None:
    reason = _verdict_reason(rig.app, "set_force", 500.0)
    assert len(reason) > 50  # more than one STATUSTEXT
    res = rig.op.send_command(rig.device, "set-force", 500, timeout=2.0)
    assert res.text == f"SET_FORCE #{res.request_id} refused: {reason}"
    key = tmp_path / "link.key"
    key.write_text(KEY.hex())
    code, _, err = _cli(rig, "cmd", rig.device, "set-force", "500", "--signing-key",
                        str(key), "--timeout", "2")
    assert code == EXIT_REFUSED and f"refused: {reason}\n" in err


def test_an_unknown_parameter_exits_4_with_the_reason(rig: Rig, tmp_path: Path) -> None:
    key = tmp_path / "link.key"
    key.write_text(KEY.hex())
    for action in (["get", "SAF_NOPE"], ["set", "SAF_NOPE", "1"]):
        code, _, err = _cli(rig, "param", rig.device, *action, "--signing-key", str(key),
                            "--timeout", "2")
        assert code == EXIT_REFUSED, err
        assert "unknown parameter 'SAF_NOPE'" in err


def test_unsigned_commands_get_no_answer(rig: Rig) -> None:
    before = rig.service.stats().codec.unsigned
    with Operator(LinkConfig(connect=(rig.endpoint,)), name="nokey", passive=True) as op:
        res = op.send_command(rig.device, "estop", timeout=0.3, retries=1)
    assert res.result is None and rig.app.state is State.STANDBY
    assert rig.service.stats().codec.unsigned >= before + 2


def test_qdd_cmd_in_time_tags_the_command(rig: Rig, tmp_path: Path) -> None:
    key = tmp_path / "link.key"
    key.write_text(KEY.hex())
    queued = rig.service.stats().gate.queued
    code, out, err = _cli(rig, "cmd", rig.device, "set-force", "6.5", "--in", "0.3",
                          "--timeout", "5", "--json", "--signing-key", str(key))
    assert code == EXIT_OK, err
    doc = json.loads(out)
    assert doc["outcome"] == "ACCEPTED" and doc["in_progress"] is True  # held, then run
    assert rig.service.stats().gate.queued == queued + 1 and rig.app.setpoint_n == 6.5
    assert rig.op.send_command(rig.device, "set-force", 6.0, timeout=2.0).accepted


def test_qdd_cmd_arms_and_the_heartbeat_goes_active(rig: Rig, tmp_path: Path) -> None:
    key = tmp_path / "link.key"
    key.write_text(KEY.hex())
    code, _, err = _cli(rig, "cmd", rig.device, "reset", "--signing-key", str(key),
                        "--timeout", "2")
    assert code == EXIT_REFUSED and "DENIED" in err  # nothing to reset in STANDBY
    code, out, err = _cli(rig, "cmd", rig.device, "arm", "5", "--signing-key", str(key),
                          "--timeout", "2")
    assert code == EXIT_OK, err
    assert "ACCEPTED" in out
    hb = _heartbeat(rig, mav2.QDD_STATE_ARMED).msg
    assert isinstance(hb, mav2.MAVLink_heartbeat_message)
    assert hb.system_status == mav2.MAV_STATE_ACTIVE
    assert hb.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED
    assert rig.app.state in (State.ARMED, State.IN_CONTACT)
