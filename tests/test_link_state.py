"""State for a late or returning operator (issue 16): the ``state`` queryable, BOOT at
start, and events recovered from the appliance's event log by a monitor that was away.

One rig (tests/linkrig.py: the real appliance in paced lockstep, the real LinkService);
an operator commands it, monitors come and go.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh
from click.testing import CliRunner

from qdd_appliance.cli.link import EXIT_OK, link_cli
from qdd_appliance.link.builders import heartbeat, high_latency
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.keys import device_keys
from qdd_appliance.link.service import LinkService
from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.eventseqs import EventSeqs
from qdd_appliance.link.station.monitor import Monitor, Received
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.link.station.view import DeviceView
from qdd_appliance.safety.states import Event, State

from .delayproxy import free_port
from .linkrig import WAIT_S, LinkedAppliance, linked_appliance, make_appliance


@pytest.fixture
def la() -> Iterator[LinkedAppliance]:
    with linked_appliance() as la:
        yield la


def _wait_state(la: LinkedAppliance, state: State) -> None:
    """Until the machine is in ``state`` (a listener's event, with a timeout)."""
    there = threading.Event()

    def on(ev: Event) -> None:  # the loop's thread
        if ev.to_state is state:
            there.set()

    la.app.machine.listeners.append(on)
    try:
        assert la.app.state is state or there.wait(WAIT_S), la.app.state.name
    finally:
        la.app.machine.listeners.remove(on)


def _events(mon: Monitor, until_seq: int) -> list[Received]:
    """QDD_EVENTs from ``mon`` until one with ``until_seq`` (or later) came."""
    got: list[Received] = []
    deadline = time.monotonic() + WAIT_S
    while not any(int(r.msg.seq) >= until_seq for r in got):
        assert time.monotonic() < deadline, [int(r.msg.seq) for r in got]
        r = mon.get(0.1)
        if r is not None and isinstance(r.msg, mav2.MAVLink_qdd_event_message):
            got.append(r)
    return got


def _last_seq(la: LinkedAppliance, tail: Monitor) -> int:
    """The machine's last event seq (as QDD_EVENT counts), once ``tail`` (a monitor that
    stays) has it live: it is then published and in the event log."""
    if la.app.state is State.BOOT:
        _wait_state(la, State.STANDBY)
    seq = la.app.machine.events[-1].seq + 1
    _events(tail, seq)
    return seq


def _query_state(session: zenoh.Session, device: str) -> dict[str, object]:
    replies = [r.ok for r in session.get(device_keys(device).query("state"), timeout=WAIT_S)
               if r.ok is not None]
    assert len(replies) == 1
    doc = json.loads(replies[0].payload.to_string())
    assert isinstance(doc, dict)
    return doc


def test_the_state_queryable_answers_state_setpoint_limits_fault_and_parameters(
        la: LinkedAppliance) -> None:
    _wait_state(la, State.STANDBY)
    with Operator(LinkConfig(connect=(la.endpoint,)), name="q", passive=True) as op:
        doc = _query_state(op.session, la.device)
        assert doc["device"] == la.device and doc["state"] == "STANDBY"
        assert doc["armed"] is False and doc["setpoint_n"] == 5.0
        limits = doc["limits"]
        assert isinstance(limits, dict) and limits["safety.force_limit_n"] == 15.0
        params = doc["parameters"]
        assert isinstance(params, dict) and params["SAF_FORCE_LIM"] == 15.0
        assert doc["last_fault"] is None and doc["last_event_seq"] >= 1
        res = op.send_command(la.device, "estop")
        assert res.result == mav2.MAV_RESULT_ACCEPTED
        _wait_state(la, State.FAULT)
        doc = _query_state(op.session, la.device)
        fault = doc["last_fault"]
        assert doc["state"] == "FAULT" and isinstance(fault, dict)
        assert "stop" in str(fault["cause"]).lower() and fault["seq"] == doc["last_event_seq"]
        log = device_keys(la.device).query("eventlog")
        bad = list(op.session.get(f"{log}?since=x", timeout=WAIT_S))
        assert [r.err.payload.to_string() for r in bad if r.err is not None] == [
            "since='x' is not a whole number (an event seq)"]


def test_boot_is_published_at_start() -> None:
    """Attached before the loop runs (as the runner does): the first HEARTBEAT says BOOT."""
    app, _clock, buses = make_appliance()
    device, endpoint = "bootrig", f"tcp/127.0.0.1:{free_port()}"
    service = LinkService(LinkConfig(device=device, listen=(endpoint,)))
    try:
        service.start()
        with Operator(LinkConfig(connect=(endpoint,)), name="b", passive=True) as op, \
                op.monitor([device]) as mon:
            assert op.wait_for(device, WAIT_S)  # declarations have crossed
            service.attach(app)  # the loop has not run: no self-test yet
            deadline = time.monotonic() + WAIT_S
            while (r := mon.get(0.1)) is None or r.name != "HEARTBEAT":
                assert time.monotonic() < deadline, "no HEARTBEAT"
        assert r.msg.custom_mode == mav2.QDD_STATE_BOOT
        assert r.msg.system_status == mav2.MAV_STATE_BOOT
    finally:
        service.close()
        for bus in buses:
            bus.shutdown()


def test_a_monitor_closed_and_restarted_mid_run_recovers_every_event_it_missed(
        la: LinkedAppliance) -> None:
    cfg = LinkConfig(connect=(la.endpoint,))
    with Operator(cfg, name="cmd") as op, Operator(cfg, name="watch", passive=True) as w, \
            Operator(cfg, name="tail", passive=True) as t, t.monitor([la.device]) as tail:
        with w.monitor([la.device]) as first:
            seen = _events(first, _last_seq(la, tail))  # BOOT -> STANDBY, at least
        had = max(int(r.msg.seq) for r in seen)
        # away: the appliance arms, makes contact, is stopped and reset
        for name, state in (("arm", State.IN_CONTACT), ("estop", State.FAULT),
                            ("reset", State.STANDBY)):
            assert op.send_command(la.device, name).result == mav2.MAV_RESULT_ACCEPTED
            _wait_state(la, state)
        now = _last_seq(la, tail)
        assert now - had >= 4  # ARMED, IN_CONTACT, FAULT, STANDBY at least
        said: list[str] = []
        with w.monitor([la.device], since=had, say=said.append) as back:
            got = _events(back, now)
        seqs = [int(r.msg.seq) for r in got]
        assert seqs == list(range(had + 1, now + 1))  # every one, once, in order
        assert all(r.recovered for r in got)
        assert back.stats().recovered == now - had
        assert said == [f"{la.device}: recovered {now - had} events (seq {had + 1}..{now}) "
                        "missed before this monitor joined"]


def test_qdd_monitor_says_how_many_it_recovered(la: LinkedAppliance) -> None:
    with Operator(LinkConfig(connect=(la.endpoint,)), name="t", passive=True) as t, \
            t.monitor([la.device]) as tail:
        last = _last_seq(la, tail)
    res = CliRunner().invoke(link_cli, ["monitor", "--once", "--device", la.device,
                                        "--connect", la.endpoint])
    assert res.exit_code == EXIT_OK, res.stderr
    assert f"{la.device}: recovered {last} event" in res.stderr


def test_event_seqs_drop_duplicates_find_gaps_and_start_over() -> None:
    s = EventSeqs({"a": 2})
    assert not s.deliver("a", 2) and s.deliver("a", 3) and not s.deliver("a", 3)
    assert s.is_gap("a", 5) and not s.is_gap("a", 4)
    s.restart("a")
    assert s.high("a") == 0 and s.deliver("a", 1)
    every = EventSeqs(7)
    assert every.high("b") == 7 and not every.deliver("b", 7) and every.deliver("b", 8)


def test_the_view_shows_each_figure_s_age_with_the_link_delay() -> None:
    beat = heartbeat(mav2.QDD_STATE_IN_CONTACT, armed=True, system_status=4)
    summary = high_latency(9.0, state=mav2.QDD_STATE_IN_CONTACT, fault_flags=0,
                           force_setpoint=5.0, force_mean=4.9, force_max=5.3,
                           position_mm=20.0, temperature_c=25.0, events=0, last_event_seq=3)
    view = DeviceView("far")
    view.update(Received("far", "telemetry", "k", beat, t=100.0))  # no estimate yet
    view.update(Received("far", "telemetry", "k", summary, t=101.0, delay_s=30.0))
    assert view.ages(now=102.0) == {"state": 2.0, "values": 31.0}
    assert view.delay_known and "(31 s old)" in view.line(now=102.0)
    assert "old)" not in view.line(now=72.5)  # fresh enough: no age shown
    doc = view.as_json(now=102.0)
    assert doc["age_s"] == {"state": 2.0, "values": 31.0} and doc["age_includes_link_delay"]
    assert "age_s" not in view.as_json()
