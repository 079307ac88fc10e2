"""The whole link at 1.5 s one-way delay (the 30 s link is tests/test_link_satellite.py, in
simulated time): a real appliance and LinkService behind a TCP
delay proxy on 127.0.0.1, two operators on the far side with the high-latency profile.

The sessions form (about 6 s: the handshake is two round trips), then three things
cross the delay at once, each about a round trip: telemetry flows with the delay, a
command with a long enough expiry is acked after a round trip, and one whose expiry
passes in flight (from the second operator) is refused as expired and not executed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.link.station.requests import CommandResult
from qdd_appliance.safety.states import State

from .delayproxy import DelayProxy
from .linkrig import linked_appliance

DELAY_S = 1.5
FORM_WITHIN_S = 45.0


def _operator(port: int, name: str) -> Operator:
    return Operator(LinkConfig(connect=(f"tcp/127.0.0.1:{port}",), profile="high-latency"),
                    name=name)


def _in_thread(send: Callable[[], CommandResult]) -> tuple[threading.Thread,
                                                             list[CommandResult]]:
    got: list[CommandResult] = []
    sender = threading.Thread(target=lambda: got.append(send()), daemon=True)
    sender.start()
    return sender, got


def _heartbeat(op: Operator, device: str) -> Any:
    with op.monitor([device], history=True) as mon:
        deadline = time.monotonic() + 4 * DELAY_S
        while time.monotonic() < deadline:
            got = mon.get(timeout=1.0)
            if got is not None and got.name == "HEARTBEAT":
                return got.msg
    return None


def test_far_operator_at_1_5_s_one_way() -> None:
    with linked_appliance(profile="high-latency", status_rate_hz=2.0) as rig:
        port = int(rig.endpoint.rsplit(":", 1)[1])
        proxy = DelayProxy(port, DELAY_S)
        proxy.start()
        op, other = _operator(proxy.port, "far"), _operator(proxy.port, "far-late")
        try:
            t0 = time.monotonic()
            assert op.wait_for(rig.device, FORM_WITHIN_S), "no session through the proxy"
            formed = time.monotonic() - t0
            assert formed >= 2 * DELAY_S  # a real handshake crossed the delay
            assert other.wait_for(rig.device, FORM_WITHIN_S), "no second session"

            # a command with a long expiry, and (from the other operator) one whose
            # expiry passes on the way; telemetry meanwhile
            ok_thread, ok = _in_thread(lambda: op.send_command(
                rig.device, "set-force", 6.0, expiry_s=60.0, retries=1, timeout=4 * DELAY_S))
            late_thread, late = _in_thread(lambda: other.send_command(
                rig.device, "set-force", 7.0, expiry_s=1.0, retries=0, timeout=4 * DELAY_S))
            beat = _heartbeat(op, rig.device)  # about one delay late
            assert beat is not None, "no HEARTBEAT through the proxy"
            assert beat.system_status == 3  # STANDBY
            for sender in (ok_thread, late_thread):
                sender.join(8 * DELAY_S)
                assert not sender.is_alive()

            # the first: acked after a round trip, executed once
            assert ok[0].accepted, ok[0].describe()
            assert ok[0].rtt_s >= 2 * DELAY_S - 0.5
            # the second: refused as expired, not executed
            assert late[0].result is not None and not late[0].accepted, late[0].describe()
            assert "expired" in late[0].text, late[0].describe()
            assert rig.app.setpoint_n == 6.0
            assert rig.app.state is State.STANDBY
        finally:
            proxy.stop()  # first: the sessions then close locally (see test_link_delay)
            op.close()
            other.close()
