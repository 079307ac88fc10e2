"""Which limit shaped the command (safety.faults.Limit, moteus's "limit" code): stable
numbers, set by ``Interlocks.limit_current`` every energised tick and shown in the
status line."""

from __future__ import annotations

import math

import pytest

from qdd_appliance.appliance.records import Snapshot
from qdd_appliance.config.app import load_config
from qdd_appliance.safety.faults import Limit
from qdd_appliance.safety.interlocks import Interlocks
from qdd_appliance.safety.record import CLEAR, Assessment

from .tickrecords import tick_record

CFG = load_config("configs/sim.toml")


def _limit(amps: float, limits: Assessment = CLEAR, **kw: object) -> tuple[float, Limit]:
    locks = Interlocks(CFG.safety, rate_hz=1000.0, fused=True)
    out = locks.limit_current(amps, limits, tick_record(0.0, **kw), max_a=6.0)
    return out, locks.active_limit


@pytest.mark.parametrize(("amps", "limits", "kw", "expected", "out"), [
    (2.0, CLEAR, {}, Limit.NONE, 2.0),
    (9.0, CLEAR, {}, Limit.CURRENT, 6.0),
    (-9.0, CLEAR, {}, Limit.CURRENT, -6.0),
    (9.0, Assessment(None, 0.5, math.inf, math.inf), {}, Limit.TEMP_DERATE, 3.0),
    (5.0, Assessment(None, 1.0, 2.5, math.inf), {}, Limit.I2T, 2.5),
    (5.0, Assessment(None, 0.5, 2.0, math.inf), {}, Limit.I2T, 2.0),
    (4.0, Assessment(None, 1.0, math.inf, 1.5), {"velocity_m_s": 0.01}, Limit.PUSH_CAP, 1.5),
    (4.0, CLEAR, {"position_m": 0.0485, "velocity_m_s": 0.01}, Limit.END_ZONE, 0.0),
])
def test_the_binding_limit_is_named(amps: float, limits: Assessment, kw: dict[str, float],
                                    expected: Limit, out: float) -> None:
    got, active = _limit(amps, limits, **kw)
    assert got == pytest.approx(out)
    assert active is expected


def test_the_numbers_are_stable() -> None:
    """Documented in docs/safety.md and carried in telemetry: append, never renumber."""
    assert [(m.name, m.value) for m in Limit] == [
        ("NONE", 0), ("CURRENT", 1), ("TEMP_DERATE", 2), ("I2T", 3), ("PUSH_CAP", 4),
        ("END_ZONE", 5)]


def test_the_status_line_names_an_active_limit() -> None:
    snap = Snapshot(1.0, "IN_CONTACT", 5.0, 5.0, 5.0, 20.0, 6.0, 30.0, 1000.0, 0,
                    active_limit=Limit.CURRENT)
    assert "limit=CURRENT" in snap.line()
    assert "limit=" not in snap._replace(active_limit=0).line()


def test_the_code_reaches_the_wire() -> None:
    """QDD_PROBE_STATE carries it (a MAVLink 2 extension field: older readers skip it)."""
    from qdd_appliance.link.dialect import qdd as mav2
    from qdd_appliance.link.telemetry import Sample, probe_state

    snap = Snapshot(1.0, "IN_CONTACT", 5.0, 5.0, 5.0, 20.0, 6.0, 30.0, 1000.0, 0,
                    active_limit=Limit.I2T)
    msg = probe_state(1.0, Sample(snap, None, None))
    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=25)
    back = mav.parse_char(msg.pack(mav))
    assert back is not None and back.active_limit == Limit.I2T == mav2.QDD_LIMIT_I2T
