"""A 30 s one-way link (a satellite modem's class of link), in simulated time.

Every clock the link's application code reads (the appliance's link service, both
operators, the delay proxy) is one :class:`~tests.delayproxy.ScaledClock` running
``SPEED`` times faster than the wall, so 30 s one way costs 0.5 s of wall time; zenoh's
own timers stay in wall time (the high-latency profile's 60 s are ample). The
appliance's control loop keeps its paced lockstep time.

Shown: the session forms (after at least a round trip), telemetry arrives, a set-force
is acked after the round trip, and a time-tagged set-force that a newer one supersedes
while it waits is answered as superseded and never reaches the appliance.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import pytest

from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station import operator as operator_module
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.link.station.requests import CommandResult
from qdd_appliance.link.station.view import DeviceView

from .delayproxy import DelayProxy, ScaledClock
from .linkrig import linked_appliance
from .waiting import wait_for

SPEED = 60.0  # simulated seconds per wall second
DELAY_S = 30.0  # one way, simulated
RTT_S = 2 * DELAY_S
WALL_WAIT_S = 30.0  # wall-clock bound on each wait below
#: a command's answer is waited for up to 6 round trips (6 s of wall time at SPEED: a
#: loaded machine's pauses are in wall time, and would count SPEED times over)


def _operator(clock: ScaledClock, port: int, name: str) -> Operator:
    return Operator(LinkConfig(connect=(f"tcp/127.0.0.1:{port}",), profile="high-latency"),
                    name=name, clock=clock.wall, monotonic=clock.monotonic)


def test_a_30_s_link_forms_delivers_acks_and_never_applies_a_superseded_command(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the grace an operator gives a refusal's STATUSTEXT after its ack is in the
    # operator's clock: at SPEED it would be 10 ms of wall time, too short on a busy
    # machine for the text the service sends right after the ack (it was missed)
    monkeypatch.setattr(operator_module, "REASON_GRACE_S",
                        operator_module.REASON_GRACE_S * SPEED)
    sim = ScaledClock(SPEED)
    with linked_appliance(profile="high-latency", status_rate_hz=1.0, wall=sim.wall,
                          monotonic=sim.monotonic) as rig:
        submitted: list[tuple[str, float]] = []
        real_submit = rig.app.submit

        def recording_submit(command: str, value: float = math.nan,
                             reply: Callable[..., None] | None = None) -> None:
            submitted.append((command, value))  # what reaches the appliance, then on
            real_submit(command, value, reply=reply)

        rig.app.submit = recording_submit  # type: ignore[method-assign]
        proxy = DelayProxy(int(rig.endpoint.rsplit(":", 1)[1]), DELAY_S, clock=sim.monotonic,
                           speed=SPEED)
        proxy.start()
        early, late = _operator(sim, proxy.port, "early"), _operator(sim, proxy.port, "late")
        try:
            t0 = sim.monotonic()
            assert early.wait_for(rig.device, WALL_WAIT_S * SPEED), "no session"
            assert late.wait_for(rig.device, WALL_WAIT_S * SPEED), "no session"
            assert sim.monotonic() - t0 >= RTT_S  # a real handshake crossed the delay
            _telemetry_arrives(early, rig.device)
            _ack_after_the_round_trip(early, rig.device)
            waiting, newer = _supersede(early, late, rig.device, sim,
                                        held=lambda: rig.service.stats().gate.queued == 1)
            assert newer.accepted, newer.describe()
            assert newer.rtt_s >= RTT_S
            assert waiting.result == mav2.MAV_RESULT_DENIED, waiting.describe()
            assert waiting.in_progress  # it was held (IN_PROGRESS) before it was superseded
            assert waiting.reason == mav2.QDD_CMD_REASON_SUPERSEDED, waiting.describe()
            assert "superseded by SET_FORCE" in waiting.text, waiting.describe()
            gate = rig.service.stats().gate
            assert (gate.queued, gate.superseded, rig.service.gate.pending) == (1, 1, 0)
            assert ("set_force", 8.0) not in submitted  # never applied, nor will it be
            assert submitted.count(("set_force", 6.0)) == 2  # each once (exactly-once)
            assert rig.app.setpoint_n == 6.0
        finally:
            proxy.stop()  # first: the sessions then close locally (see test_link_delay)
            early.close()
            late.close()


def _telemetry_arrives(op: Operator, device: str) -> None:
    """A HEARTBEAT comes, and the view knows it is a link delay old (the monitor's
    event-log query measured the round trip)."""
    view = DeviceView(device)
    with op.monitor([device]) as mon:
        got = None
        end = time.monotonic() + WALL_WAIT_S
        while got is None or got.name != "HEARTBEAT" or math.isnan(got.delay_s):
            assert time.monotonic() < end, "no HEARTBEAT through the 30 s link"
            got = mon.get(timeout=0.5)
            if got is not None:
                view.update(got)
    assert got.msg.system_status == mav2.MAV_STATE_STANDBY
    assert got.delay_s >= DELAY_S * 0.9  # half the measured round trip
    assert view.ages(got.t)["state"] >= DELAY_S * 0.9 and view.delay_known


def _ack_after_the_round_trip(op: Operator, device: str) -> None:
    res = op.send_command(device, "set-force", 6.0, expiry_s=10 * RTT_S, retries=0,
                          timeout=6 * RTT_S)
    assert res.accepted, res.describe()
    assert res.rtt_s >= RTT_S and res.attempts == 1


def _supersede(early: Operator, late: Operator, device: str, sim: ScaledClock, *,
               held: Callable[[], bool]) -> tuple[CommandResult, CommandResult]:
    """``early`` sends set-force 8 N tagged for 3 round trips ahead; once the appliance
    holds it, ``late`` sends set-force 6 N, which supersedes it."""
    results: dict[str, CommandResult] = {}
    not_before = sim.wall() + 3 * RTT_S

    def send_waiting() -> None:
        results["waiting"] = early.send_command(
            device, "set-force", 8.0, expiry_s=10 * RTT_S, retries=0, timeout=6 * RTT_S,
            not_before=not_before)

    sender = threading.Thread(target=send_waiting, name="early-operator")
    sender.start()
    wait_for(held, timeout=WALL_WAIT_S, what="the appliance holding the tagged command")
    results["newer"] = late.send_command(device, "set-force", 6.0, expiry_s=10 * RTT_S,
                                         retries=0, timeout=6 * RTT_S)
    sender.join(WALL_WAIT_S)
    assert not sender.is_alive()
    return results["waiting"], results["newer"]
