"""The whole link at 1.5 s one-way delay (the 30 s link is tests/test_link_satellite.py, in
simulated time): a real appliance and LinkService behind a TCP
delay proxy on 127.0.0.1, an operator on the far side with the high-latency profile.

The session forms (about 6 s: the handshake is two round trips), telemetry flows
with the delay, a command with a long enough expiry is acked after a round trip,
and one whose expiry passes in flight is refused as expired and not executed.
"""

from __future__ import annotations

import time

from qdd_appliance.link.session import LinkConfig
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.safety.states import State

from .delayproxy import DelayProxy
from .linkrig import linked_appliance

DELAY_S = 1.5
FORM_WITHIN_S = 45.0


def test_far_operator_at_1_5_s_one_way() -> None:
    with linked_appliance(profile="high-latency", status_rate_hz=2.0) as rig:
        port = int(rig.endpoint.rsplit(":", 1)[1])
        proxy = DelayProxy(port, DELAY_S)
        proxy.start()
        op = Operator(LinkConfig(connect=(f"tcp/127.0.0.1:{proxy.port}",),
                                 profile="high-latency"), name="far")
        try:
            t0 = time.monotonic()
            assert op.wait_for(rig.device, FORM_WITHIN_S), "no session through the proxy"
            formed = time.monotonic() - t0
            assert formed >= 2 * DELAY_S  # a real handshake crossed the delay

            # telemetry flows, about one delay late
            with op.monitor([rig.device], history=True) as mon:
                beat = None
                deadline = time.monotonic() + 4 * DELAY_S
                while beat is None and time.monotonic() < deadline:
                    got = mon.get(timeout=1.0)
                    if got is not None and got.name == "HEARTBEAT":
                        beat = got.msg
            assert beat is not None, "no HEARTBEAT through the proxy"
            assert beat.system_status == 3  # STANDBY

            # a command with a long expiry: acked after a round trip, executed once
            ok = op.send_command(rig.device, "set-force", 6.0, expiry_s=60.0, retries=1,
                                 timeout=4 * DELAY_S)
            assert ok.accepted, ok.describe()
            assert ok.rtt_s >= 2 * DELAY_S - 0.5
            assert rig.app.setpoint_n == 6.0

            # a command whose expiry passes on the way: refused as expired, not executed
            late = op.send_command(rig.device, "set-force", 7.0, expiry_s=1.0, retries=0,
                                   timeout=4 * DELAY_S)
            assert late.result is not None and not late.accepted, late.describe()
            assert "expired" in late.text, late.describe()
            assert rig.app.setpoint_n == 6.0
            assert rig.app.state is State.STANDBY
        finally:
            proxy.stop()  # first: the sessions then close locally (see test_link_delay)
            op.close()
