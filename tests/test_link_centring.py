"""Travel centring over the link, through real zenoh on loopback: a request the appliance's
centring makes reaches a subscriber as QDD_CENTRING_REQUEST on the telemetry key and as
JSON on ``qdd/D/arm/centring`` (for arm controllers that do not speak MAVLink)."""

from __future__ import annotations

import json
import queue

from qdd_appliance.appliance.centring import CentringWatch
from qdd_appliance.control.centring import URGENCY_URGENT, CentringParams, CentringRequest
from qdd_appliance.link import keys
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.frames import MavCodec
from qdd_appliance.link.outbox import RELIABLE_QOS, qos_for_key
from qdd_appliance.link.session import LinkConfig, open_session

from .linkrig import linked_appliance
from .waiting import WAIT_S, wait_for


def test_the_arm_key_is_ours_reliable_and_json() -> None:
    k = keys.device_keys("dev1")
    assert k.arm_centring == "qdd/dev1/arm/centring"
    assert keys.key_kind(k.arm_centring) == "arm"
    assert keys.key_kind("qdd/dev1/arm/other") is None
    assert qos_for_key(k.arm_centring) == RELIABLE_QOS


def test_a_subscriber_receives_the_mavlink_message_and_the_json() -> None:
    with linked_appliance() as la:
        k = keys.device_keys(la.device)
        watch = CentringWatch(CentringParams(enabled=True), 1000.0)
        la.app.centring = watch  # the loop's centring, as [centring] enabled builds it
        mav: queue.Queue[bytes] = queue.Queue()
        arm: queue.Queue[tuple[bytes, str]] = queue.Queue()
        with open_session(LinkConfig(connect=(la.endpoint,))) as s:
            s.declare_subscriber(k.telemetry("QDD_CENTRING_REQUEST"),
                                 lambda sm: mav.put(sm.payload.to_bytes()))
            s.declare_subscriber(k.arm_centring, lambda sm: arm.put(
                (sm.payload.to_bytes(), str(sm.encoding))))
            sent: list[CentringRequest] = []

            def offered_and_seen() -> bool:  # offer one request a poll until both arrive
                if mav.empty() or arm.empty():
                    r = CentringRequest(la.app.clock.now(), len(sent) + 1, 0.0123,
                                        URGENCY_URGENT, 0.046, 0.049)
                    sent.append(r)
                    watch.outbox.append(r)
                    return False
                return True

            wait_for(offered_and_seen, WAIT_S, "the centring request on both keys")
            frame = mav.get_nowait()
            payload, encoding = arm.get_nowait()
    msgs = MavCodec(255, 190).parse(frame)
    assert len(msgs) == 1 and isinstance(msgs[0], mav2.MAVLink_qdd_centring_request_message)
    m = msgs[0]
    assert 1 <= m.seq <= len(sent)
    assert abs(m.distance - 0.0123) < 1e-6 and m.urgency == URGENCY_URGENT
    assert abs(m.position - 0.046) < 1e-6 and abs(m.travel - 0.049) < 1e-6
    doc = json.loads(payload)
    assert encoding.startswith("application/json")
    assert doc["distance_m"] == 0.0123 and doc["urgency"] == URGENCY_URGENT
    assert doc["position_m"] == 0.046 and doc["travel_m"] == 0.049
    assert 1 <= doc["seq"] <= len(sent) and doc["time_boot_ms"] >= 0
