"""The MAVLink dialect: qdd.xml, the committed generated module, and its regeneration."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from types import ModuleType

import pytest
from pymavlink.dialects.v20 import all as stock_all
from pymavlink.dialects.v20 import common as stock_common

from qdd_appliance.errors import LinkError, QddError
from qdd_appliance.link.dialect import qdd, regenerate
from qdd_appliance.safety.faults import Fault
from qdd_appliance.safety.states import State

QDD_IDS = {"QDD_PROBE_STATE": 59900, "QDD_LOOP_STATS": 59901, "QDD_HIGH_LATENCY": 59902,
           "QDD_EVENT": 59903, "QDD_CENTRING_REQUEST": 59904, "QDD_FORCE_PROFILE_ITEM": 59905}
QDD_COMMANDS = ["ARM", "DISARM", "SET_FORCE", "RELEASE", "RETRACT", "ESTOP", "RESET_FAULT",
                "SET_ZERO", "PLAY_PROFILE", "STOP_PROFILE"]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """qdd.xml regenerated now, into a temporary file."""
    return regenerate.generate(tmp_path_factory.mktemp("dialect") / "qdd.py")


def _load(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location("qdd_fresh", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _qdd_enums(module: ModuleType) -> dict[str, dict[int, str]]:
    return {name: {v: e.name for v, e in entries.items()}
            for name, entries in module.enums.items()}


def test_committed_module_is_what_the_generator_writes(fresh: Path) -> None:
    recorded = regenerate.generated_with(regenerate.GENERATED)
    if recorded != regenerate.pymavlink_version():
        pytest.skip(f"qdd.py was generated with pymavlink {recorded}, this is "
                    f"{regenerate.pymavlink_version()}: the wire contract test still runs")
    assert fresh.read_bytes() == regenerate.GENERATED.read_bytes(), (
        "qdd.py is stale: run python -m qdd_appliance.link.dialect.regenerate")


def test_regeneration_is_reproducible(fresh: Path, tmp_path: Path) -> None:
    again = regenerate.generate(tmp_path / "again.py")
    assert again.read_bytes() == fresh.read_bytes()


def test_committed_module_has_the_xml_wire_contract(fresh: Path) -> None:
    """Whatever pymavlink generated qdd.py: the same ids, CRC extras, fields and enums."""
    new = _load(fresh)
    assert set(new.mavlink_map) == set(qdd.mavlink_map)
    for msgid, cls in new.mavlink_map.items():
        old = qdd.mavlink_map[msgid]
        assert (cls.msgname, cls.crc_extra, cls.ordered_fieldnames, cls.fieldtypes) == (
            old.msgname, old.crc_extra, old.ordered_fieldnames, old.fieldtypes), cls.msgname
    assert _qdd_enums(new) == _qdd_enums(qdd)


def test_the_generated_module_is_common_plus_ours() -> None:
    ours = {cls.msgname: (msgid, cls.crc_extra) for msgid, cls in qdd.mavlink_map.items()}
    stock = {cls.msgname: (msgid, cls.crc_extra) for msgid, cls in stock_common.mavlink_map.items()}
    assert {k: v for k, v in ours.items() if not k.startswith("QDD_")} == stock
    assert {k: v[0] for k, v in ours.items() if k.startswith("QDD_")} == QDD_IDS
    assert qdd.DIALECT == "qdd"
    assert qdd.WIRE_PROTOCOL_VERSION == "2.0"


def test_private_ids_collide_with_no_published_dialect() -> None:
    assert not set(QDD_IDS.values()) & set(stock_all.mavlink_map)
    stock_cmds = set(stock_all.enums["MAV_CMD"])
    for name in QDD_COMMANDS:
        value = getattr(qdd, f"MAV_CMD_QDD_{name}")
        assert 59900 <= value <= 59999 and value not in stock_cmds, name
    assert len({getattr(qdd, f"MAV_CMD_QDD_{n}") for n in QDD_COMMANDS}) == len(QDD_COMMANDS)


def test_states_match_the_state_machine() -> None:
    dialect = {e.name: v for v, e in qdd.enums["QDD_STATE"].items()
               if v != qdd.QDD_STATE_ENUM_END}
    assert dialect == {f"QDD_STATE_{s.name}": s.value for s in State}


def test_every_fault_flag_has_its_dialect_bit() -> None:
    flags = qdd.enums["QDD_FAULT_FLAGS"]
    assert flags.bitmask
    by_name = {e.name: v for v, e in flags.items()}
    for fault in Fault:
        if fault.value:
            assert by_name.get(f"QDD_FAULT_{fault.name}") == fault.value, fault.name
    bits = [v for v in by_name.values() if v != qdd.QDD_FAULT_FLAGS_ENUM_END]
    assert all(b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits)


def test_every_command_documents_request_id_and_expiry() -> None:
    xml = regenerate.DIALECT_XML.read_text(encoding="utf-8")
    for name in QDD_COMMANDS:
        entry = re.search(rf'name="MAV_CMD_QDD_{name}".*?</entry>', xml, re.S)
        assert entry is not None, name
        body = entry.group(0)
        assert 'index="5" label="Request id"' in body, name
        assert 'index="6" label="Expiry high"' in body, name
        assert 'index="7" label="Expiry low"' in body, name


def test_generator_errors_are_link_errors(tmp_path: Path) -> None:
    missing = tmp_path / "missing.xml"
    missing.write_text('<?xml version="1.0"?>\n<mavlink><include>nowhere.xml</include>'
                       "<messages/></mavlink>\n", encoding="utf-8")
    with pytest.raises(LinkError, match=r"nowhere\.xml"):
        regenerate.generate(tmp_path / "out.py", missing)
    invalid = tmp_path / "invalid.xml"
    invalid.write_text('<?xml version="1.0"?>\n<mavlink><messages><message id="59998" '
                       'name="BROKEN"><field type="float" name="a b">x</field></message>'
                       "</messages></mavlink>\n", encoding="utf-8")
    with pytest.raises(QddError, match="mavgen failed"):
        regenerate.generate(tmp_path / "out.py", invalid)
    assert not (tmp_path / "out.py").exists()


def test_main_writes_where_asked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert regenerate.main([str(tmp_path / "x.py")]) == 0
    assert regenerate.generated_with(tmp_path / "x.py") == regenerate.pymavlink_version()
    assert "wrote" in capsys.readouterr().out
