"""The parameter table (ids, PARAM_* answers) and the atomic parameter store."""

from __future__ import annotations

import math
import os
import re
import struct
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as stock

from qdd_appliance.config.app import load_config
from qdd_appliance.config.layered import Override
from qdd_appliance.link import params as P
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import MavCodec
from qdd_appliance.link.params import (
    INTEGER_KEYS,
    PARAM_IDS,
    ParamStore,
    ParamStoreError,
    ParamTable,
    short_float32,
)
from qdd_appliance.safety.limits import BOUNDS

OFFERED = ["control.force_n", "control.kp", "control.ki", "control.kd",
           *(f"safety.{k}" for k in BOUNDS)]


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


# -- the table ------------------------------------------------------------------------

def test_every_offered_key_has_a_short_unique_id() -> None:
    assert set(OFFERED) == set(PARAM_IDS)  # a new safety key needs an id here
    ids = list(PARAM_IDS.values())
    assert len(set(ids)) == len(ids)
    for pid in ids:
        assert re.fullmatch(r"(CTL|SAF)_[A-Z0-9_]+", pid) and len(pid) <= P.PARAM_ID_LEN
    integers = {"safety.encoder_glitch_limit", "safety.status_timeout_periods",
                "safety.bus_error_limit", "safety.deadline_burst"}
    assert integers == INTEGER_KEYS


def test_table_follows_the_id_order_and_reports_unmapped_keys() -> None:
    t = ParamTable(["safety.force_limit_n", "control.force_n", "control.new_thing"])
    assert [(e.param_id, e.index) for e in t.entries] == [("CTL_FORCE", 0),
                                                           ("SAF_FORCE_LIM", 1)]
    assert t.unmapped == ("control.new_thing",) and len(t) == 2
    # without a PID, no gains
    assert ParamTable(k for k in OFFERED if k not in ("control.kp", "control.ki",
                                                      "control.kd")).by_id("CTL_KP") is None


def test_list_answers_read_with_stock_pymavlink() -> None:
    t = ParamTable(OFFERED)
    values = {k: float(i) + 0.5 for i, k in enumerate(OFFERED)}
    msgs = t.list_messages(values)
    codec, rx = MavCodec(1, 25), stock.MAVLink(None)
    got = [rx.parse_buffer(codec.pack(m))[0] for m in msgs]
    assert [g.param_index for g in got] == list(range(len(OFFERED)))
    assert {g.param_count for g in got} == {len(OFFERED)}
    assert {g.param_type for g in got} == {stock.MAV_PARAM_TYPE_REAL32}
    by_id = {g.param_id: g.param_value for g in got}
    assert by_id["SAF_FORCE_LIM"] == values["safety.force_limit_n"]
    assert by_id["SAF_ENDZONE_SPD"] == values["safety.end_zone_speed_m_s"]  # 15 chars


def test_lookup_by_index_or_id() -> None:
    t = ParamTable(OFFERED)
    assert t.lookup("", 0) == t.by_id("CTL_FORCE")
    assert t.lookup("SAF_TEMP_TRIP", -1) == t.by_key("safety.temp_trip_c")
    assert t.lookup("NOPE", -1) is None and t.lookup("", 999) is None


def _set(pid: str, value: float) -> qdd.MAVLink_param_set_message:
    msg = qdd.MAVLink_param_set_message(1, 25, pid.encode(), value, P.PARAM_TYPE)
    (got,) = MavCodec(1, 25).parse(MavCodec(255, 190).pack(msg))
    assert isinstance(got, qdd.MAVLink_param_set_message)
    return got


def test_parse_set_reads_the_value_as_typed() -> None:
    t = ParamTable(OFFERED)
    parsed = t.parse_set(_set("SAF_TRAVEL_MAX", 0.049))
    assert not isinstance(parsed, str)
    entry, value = parsed
    assert entry.key == "safety.travel_max_m" and value == 0.049  # not 0.04899999871...
    assert t.parse_set(_set("SAF_NOPE", 1.0)) == "unknown parameter 'SAF_NOPE'"
    assert "finite" in str(t.parse_set(_set("CTL_KP", math.nan)))


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_short_float32_is_the_same_float32(x: float) -> None:
    s = short_float32(x)
    assert f32(s) == f32(x)
    mantissa = repr(s).split("e")[0].replace("-", "").replace(".", "").strip("0")
    assert len(mantissa) <= 9  # at most float32's 9 significant digits


def test_value_text() -> None:
    assert P.value_text("safety.deadline_burst", 50.0) == "50"
    assert P.value_text("safety.force_limit_n", 12.0) == "12.0"
    assert P.value_text("control.kp", 0.049) == "0.049"


# -- the store --------------------------------------------------------------------------

def test_store_round_trip_and_format(tmp_path: Path) -> None:
    path = tmp_path / "state" / "params.toml"
    s = ParamStore(path)
    assert s.load() == [] and s.problems == []  # no file yet: nothing, no problem
    s.set("safety.force_limit_n", 12.0)
    s.set("control.kp", 0.049)
    s.set("safety.deadline_burst", 80.0)
    text = path.read_text()
    assert "control.kp = 0.049\n" in text and "safety.deadline_burst = 80\n" in text
    assert text.index("control.kp") < text.index("safety.force_limit_n")
    assert oct(path.stat().st_mode & 0o777) == "0o644"
    again = ParamStore(path)
    assert again.load() == [("control.kp", "0.049"), ("safety.force_limit_n", "12.0"),
                            ("safety.deadline_burst", "80")]
    assert again.problems == [] and again.origin == f"persisted {path}"
    assert list(tmp_path.glob("state/.*")) == []  # no temporary left


def test_loaded_pairs_are_configuration_overrides(tmp_path: Path) -> None:
    s = ParamStore(tmp_path / "p.toml")
    s.set("safety.force_limit_n", 12.5)
    s.set("safety.status_timeout_periods", 40.0)
    s.set("control.kp", 0.25)
    overrides = [Override(k, text, s.origin) for k, text in ParamStore(s.path).load()]
    cfg = load_config("configs/sim.toml", env={}, overrides=overrides)
    assert cfg.safety.force_limit_n == 12.5 and cfg.safety.status_timeout_periods == 40
    assert cfg.control.kp == 0.25
    assert f"persisted {s.path}: control.kp=0.25" in cfg.overrides


def test_an_interrupted_save_leaves_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "params.toml"
    s = ParamStore(path)
    s.set("safety.force_limit_n", 12.0)
    # a crash after the temporary was half written, before the rename
    stale = tmp_path / ".params.toml.abc123.tmp"
    stale.write_text("safety.force_limit_n = 1")
    fresh = ParamStore(path)
    assert fresh.load() == [("safety.force_limit_n", "12.0")]
    assert len(fresh.problems) == 1 and "interrupted save" in fresh.problems[0]
    fresh.set("safety.ft_dropout_s", 0.2)  # the next save clears it away
    assert not stale.exists()
    assert ParamStore(path).load() == [("safety.force_limit_n", "12.0"),
                                       ("safety.ft_dropout_s", "0.2")]


def test_a_failing_rename_keeps_the_old_file_and_no_temporary(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "params.toml"
    s = ParamStore(path)
    s.set("safety.force_limit_n", 12.0)
    before = path.read_bytes()

    def crash(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(ParamStoreError, match="No space left"):
        s.set("safety.force_limit_n", 13.0)
    assert path.read_bytes() == before and s.values == {"safety.force_limit_n": 12.0}
    assert [p.name for p in tmp_path.iterdir()] == ["params.toml"]


def test_a_corrupt_store_is_reported_and_ignored(tmp_path: Path) -> None:
    path = tmp_path / "params.toml"
    path.write_bytes(b"safety.force_limit_n = = 3\n\xff")
    s = ParamStore(path)
    assert s.load() == []
    assert len(s.problems) == 1 and "unreadable" in s.problems[0]
    s.set("control.kp", 0.5)  # the first accepted set writes a good file
    assert ParamStore(path).load() == [("control.kp", "0.5")]


def test_bad_entries_are_ignored_key_by_key(tmp_path: Path) -> None:
    path = tmp_path / "params.toml"
    path.write_text("\n".join([
        "control.kp = 0.5",
        "control.colour = 3.0",  # unknown
        "bus.channel = 'can1'",  # not a link parameter
        "safety.force_limit_n = 25.0",  # above the 20 N ceiling
        "safety.deadline_burst = 7.5",  # not whole
        "safety.ft_dropout_s = 'soon'",  # not a number
        "safety.end_zone_m = true",  # not a number
        "safety.release_rate_n_s = nan",  # not finite
        "control.ki = -1.0",  # negative
        "safety.temp_trip_c = 75",  # fine (an integer for a number key)
    ]))
    s = ParamStore(path)
    assert s.load() == [("control.kp", "0.5"), ("safety.temp_trip_c", "75.0")]
    joined = "\n".join(s.problems)
    for key in ("control.colour", "bus.channel", "safety.force_limit_n",
                "safety.deadline_burst", "safety.ft_dropout_s", "safety.end_zone_m",
                "safety.release_rate_n_s", "control.ki"):
        assert key in joined
    assert len(s.problems) == 8


def test_unknown_keys_cannot_be_stored(tmp_path: Path) -> None:
    with pytest.raises(ParamStoreError, match="not a link parameter"):
        ParamStore(tmp_path / "p.toml").set("bus.channel", 1.0)
