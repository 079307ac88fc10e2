"""The link service's parameters (list, read, set, persist) and its configuration's checks.

The rig is in tests/servicehelp.py.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from qdd_appliance.errors import ConfigError
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.service import LinkServiceConfig

from .servicehelp import (
    KEY,
    US,
    Msg,
    Operator,
    RigFactory,
    make_rig_fixture,  # noqa: F401 (make_rig_fixture: the make_rig fixture)
)
from .waiting import wait_for


def _param_set(pid: str, value: float) -> Msg:
    return qdd.MAVLink_param_set_message(US[0], US[1], pid.encode(), value,
                                         qdd.MAV_PARAM_TYPE_REAL32)


def _param_value(op: Operator, pid: str, start: int) -> Msg:
    return op.wait_for(lambda k, m: k == op.keys.ack and m.get_type() == "PARAM_VALUE"
                       and m.param_id == pid, start=start, what=f"PARAM_VALUE {pid}")


def test_parameters_list_read_set_refuse_and_persist(make_rig: RigFactory) -> None:
    rig = make_rig()
    op, app = rig.operator, rig.app
    mark = op.mark()
    op.put(qdd.MAVLink_param_request_list_message(US[0], US[1]))
    n = len(app.parameters())
    last = op.wait_for(lambda k, m: m.get_type() == "PARAM_VALUE" and m.param_index == n - 1,
                       start=mark, what="the last PARAM_VALUE")
    assert last.param_count == n
    mark = op.mark()
    op.put(_param_set("SAF_FORCE_LIM", 25.0))  # above the 20 N ceiling
    old = _param_value(op, "SAF_FORCE_LIM", mark)
    assert old.param_value == 15.0 and app.cfg.safety.force_limit_n == 15.0
    op.text("SAF_FORCE_LIM refused: safety.force_limit_n: must be within 1 .. 20",
            start=mark, key=op.keys.ack)
    mark = op.mark()
    op.put(_param_set("SAF_FORCE_LIM", 12.5))
    new = _param_value(op, "SAF_FORCE_LIM", mark)
    assert new.param_value == 12.5 and app.cfg.safety.force_limit_n == 12.5
    mark = op.mark()
    op.put(qdd.MAVLink_param_request_read_message(US[0], US[1], b"SAF_FORCE_LIM", -1))
    assert _param_value(op, "SAF_FORCE_LIM", mark).param_value == 12.5
    wait_for(lambda: rig.service.stats().params_saved >= 1, what="the parameters saved")
    assert "safety.force_limit_n = 12.5\n" in rig.params_path.read_text()
    mark = op.mark()
    op.put(_param_set("SAF_NOPE", 1.0))
    op.text("PARAM_SET refused: unknown parameter 'SAF_NOPE'", start=mark)


@pytest.mark.parametrize(("changes", "key"), [
    ({"probe_rate_hz": 0.0}, "link.probe_rate_hz"),
    ({"probe_rate_hz": 5000.0}, "link.probe_rate_hz"),
    ({"system_id": 0}, "link.system_id"),
    ({"ring_capacity": 0}, "link.ring_capacity"),
    ({"operator_timeout_s": -1.0}, "link.operator_timeout_s"),
    ({"signing_key": "abc"}, "link.signing_key"),
    ({"signing_key": KEY.hex(), "signing_key_file": "/k"}, "link.signing_key_file"),
    ({"require_operator": "yes"}, "link.require_operator"),
    ({"params_path": ""}, "link.params_path"),
])
def test_config_errors_name_the_key(changes: dict[str, Any], key: str) -> None:
    with pytest.raises(ConfigError) as e:
        LinkServiceConfig(**changes)
    assert e.value.key == key


def test_signing_key_file(tmp_path: Path) -> None:
    raw, hexed, bad = tmp_path / "raw", tmp_path / "hex", tmp_path / "bad"
    raw.write_bytes(KEY)
    hexed.write_text(KEY.hex() + "\n")
    bad.write_text("nope")
    for p in (raw, hexed):
        s = LinkServiceConfig(signing_key_file=str(p)).signing()
        assert s is not None and s.secret_key == KEY
    for p in (bad, tmp_path / "missing"):
        with pytest.raises(ConfigError) as e:
            LinkServiceConfig(signing_key_file=str(p)).signing()
        assert e.value.key == "link.signing_key_file"
    assert LinkServiceConfig().signing() is None
    assert KEY.hex() not in repr(LinkServiceConfig(signing_key=KEY.hex()))
    assert LinkServiceConfig().operator_timeout("high-latency") == 120.0
