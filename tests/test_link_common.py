"""Stock pymavlink with MAVLink's common dialect alone decodes what the appliance sends
a ground station: HEARTBEAT and HIGH_LATENCY2 (issue 16), straight off zenoh."""

from __future__ import annotations

import threading

import zenoh
from pymavlink.dialects.v20 import common

from qdd_appliance.link.highlatency2 import FORCE_STEP_N, failure_flags
from qdd_appliance.link.keys import device_keys

from .linkrig import WAIT_S, linked_appliance


def test_stock_common_pymavlink_decodes_heartbeat_and_high_latency2() -> None:
    with linked_appliance(high_latency_period_s=0.5) as la:
        keys = device_keys(la.device)
        got: dict[str, list[bytes]] = {"HEARTBEAT": [], "HIGH_LATENCY2": []}
        both = threading.Event()

        def on(sample: zenoh.Sample) -> None:  # zenoh's thread: keep the frame
            name = str(sample.key_expr).rsplit("/", 1)[1]
            got[name].append(sample.payload.to_bytes())
            if all(got.values()):
                both.set()

        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", f'["{la.endpoint}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(conf) as s:
            subs = [s.declare_subscriber(keys.telemetry(n), on) for n in got]
            try:
                assert both.wait(WAIT_S), {k: len(v) for k, v in got.items()}
            finally:
                for sub in subs:
                    sub.undeclare()
    mav = common.MAVLink(None)
    hb = mav.parse_buffer(got["HEARTBEAT"][-1])
    hl = mav.parse_buffer(got["HIGH_LATENCY2"][-1])
    assert hb is not None and [m.get_type() for m in hb] == ["HEARTBEAT"]
    assert hl is not None and [m.get_type() for m in hl] == ["HIGH_LATENCY2"]
    beat, summary = hb[0], hl[0]
    assert beat.type == common.MAV_TYPE_SERVO == summary.type
    assert beat.autopilot == common.MAV_AUTOPILOT_INVALID == summary.autopilot
    assert summary.custom_mode == beat.custom_mode  # the appliance's state (STANDBY)
    assert summary.custom0 == round(5.0 / FORCE_STEP_N)  # the 5 N setpoint
    assert summary.failure_flags == 0 and summary.temperature_air == 25
    assert (summary.get_srcSystem(), summary.get_srcComponent()) == (1, 25)


def test_faults_map_to_hl_failure_flags() -> None:
    link_loss, estop, travel = 16384, 32768, 4
    assert failure_flags(0) == 0
    assert failure_flags(link_loss) == common.HL_FAILURE_FLAG_OFFBOARD_LINK
    assert failure_flags(estop | travel) == (common.HL_FAILURE_FLAG_RC_RECEIVER
                                             | common.HL_FAILURE_FLAG_GEOFENCE)
