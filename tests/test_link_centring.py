"""Travel centring over the link, through real zenoh on loopback: a request the appliance's
centring makes reaches a subscriber as QDD_CENTRING_REQUEST on the telemetry key and as
JSON on ``qdd/D/arm/centring`` (for arm controllers that do not speak MAVLink)."""

from __future__ import annotations

import json
import queue
from collections.abc import Callable

import pytest

from qdd_appliance.appliance.centring import CentringWatch
from qdd_appliance.control.centring import (
    URGENCY_ADVISORY,
    URGENCY_NONE,
    URGENCY_URGENT,
    CentringParams,
    CentringRequest,
)
from qdd_appliance.link import keys
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.frames import MavCodec
from qdd_appliance.link.outbox import RELIABLE_QOS, qos_for_key
from qdd_appliance.link.session import LinkConfig, open_session
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.link.station.view import DeviceView, Views

from .linkrig import LinkedAppliance, linked_appliance
from .test_link_state import _query_state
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


#: a watch the loop steps once in 1000 simulated s: what the test sets stays as it is
_HELD = CentringParams(enabled=True, update_hz=0.001)


def _offer(watch: CentringWatch, la: LinkedAppliance, seq: int, distance_m: float,
           urgency: int) -> CentringRequest:
    r = CentringRequest(la.app.clock.now(), seq, distance_m, urgency, 0.046, 0.049)
    watch.outbox.append(r)  # as the loop's centring hands it to the link
    return r


def test_the_monitor_shows_the_open_request_and_clears_it_on_urgency_0() -> None:
    with linked_appliance() as la:
        watch = CentringWatch(_HELD, 1000.0)
        la.app.centring = watch
        views = Views()
        with Operator(LinkConfig(connect=(la.endpoint,)), name="m", passive=True) as op, \
                op.monitor([la.device], history=False) as mon:

            def seen(want: Callable[[DeviceView], bool], offer: Callable[[], object]
                     ) -> Callable[[], bool]:
                def cond() -> bool:  # offer one a poll until the view shows it
                    view = views.devices.get(la.device)
                    if view is not None and want(view):
                        return True
                    offer()
                    r = mon.get(0.05)  # then what is queued, without waiting for more
                    while r is not None:
                        views.update(r)
                        r = mon.get(0.0)
                    return False
                return cond

            wait_for(seen(lambda v: v.centring is not None,
                          lambda: _offer(watch, la, 7, -0.0123, URGENCY_URGENT)),
                     WAIT_S, "the centring request in the monitor's view")
            view = views.devices[la.device]
            assert view.centring == (7, pytest.approx(-0.0123), URGENCY_URGENT)
            assert "centring -12.3 mm urgent #7" in view.line()
            assert view.as_json()["centring"] == {
                "seq": 7, "distance_m": -0.0123, "urgency": URGENCY_URGENT}
            wait_for(seen(lambda v: v.centring is None,
                          lambda: _offer(watch, la, 8, 0.0, URGENCY_NONE)),
                     WAIT_S, "the cleared request to clear the monitor's view")
    assert "centring" not in view.line() and view.as_json()["centring"] is None


def test_the_state_queryable_carries_the_centring_status() -> None:
    with linked_appliance() as la, \
            Operator(LinkConfig(connect=(la.endpoint,)), name="q", passive=True) as op:
        off = _query_state(op.session, la.device)["centring"]
        assert off == {"enabled": False, "active": False, "last": None}
        watch = CentringWatch(_HELD, 1000.0)
        la.app.centring = watch
        assert _query_state(op.session, la.device)["centring"] == {
            "enabled": True, "active": False, "last": None}
        watch.policy.active = True  # an episode open, as the policy opens one in contact
        watch.last = r = CentringRequest(la.app.clock.now(), 3, 0.008, URGENCY_ADVISORY,
                                         0.041, 0.049)
        doc = _query_state(op.session, la.device)["centring"]
    assert isinstance(doc, dict) and doc["enabled"] is True and doc["active"] is True
    last = doc["last"]
    assert isinstance(last, dict) and last["seq"] == 3 and last["urgency"] == URGENCY_ADVISORY
    assert last["distance_m"] == 0.008 and last["position_m"] == 0.041
    assert last["travel_m"] == 0.049 and last["t_s"] is not None and last["t_s"] >= 0.0
    assert r.seq == 3


def test_the_view_drops_a_centring_request_when_contact_ends() -> None:
    """The appliance ends centring with contact; a monitor that missed the urgency-0
    message (a lossy link) must not keep showing the old request."""
    from qdd_appliance.link.station.monitor import Received

    view = DeviceView("d")

    def beat(state: int, t: float) -> Received:
        msg = mav2.MAVLink_heartbeat_message(mav2.MAV_TYPE_GENERIC, mav2.MAV_AUTOPILOT_INVALID,
                                             0, state, mav2.MAV_STATE_ACTIVE, 3)
        return Received("d", "telemetry", "k", msg, t=t)

    request = mav2.MAVLink_qdd_centring_request_message(1000, 4, 0.012, 1, 0.045, 0.052)
    view.update(beat(mav2.QDD_STATE_IN_CONTACT, 0.0))
    view.update(Received("d", "telemetry", "k", request, t=0.1))
    assert view.centring == (4, pytest.approx(0.012), 1)
    view.update(beat(mav2.QDD_STATE_IN_CONTACT, 1.0))  # still in contact: it stays
    assert view.centring is not None
    view.update(beat(mav2.QDD_STATE_RELEASING, 2.0))  # its urgency-0 never came
    assert view.centring is None
