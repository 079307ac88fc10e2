"""The far operator's prediction of the present (issue 16): the setpoint held in
contact, the breathing fitted to the received positions; marked as predicted."""

from __future__ import annotations

import math

import numpy as np

from qdd_appliance.link.builders import high_latency
from qdd_appliance.link.dialect import qdd as mav2
from qdd_appliance.link.station.monitor import Received
from qdd_appliance.link.station.predict import Predictor
from qdd_appliance.link.station.view import DeviceView

PERIOD_S, AMPLITUDE_MM, MEAN_MM = 4.0, 9.9, 20.0


def breathing(t: float) -> float:
    return MEAN_MM + AMPLITUDE_MM * math.sin(2 * math.pi * t / PERIOD_S + 0.3)


def test_the_breathing_is_predicted_a_link_delay_ahead() -> None:
    p = Predictor()
    rng = np.random.default_rng(1)
    for k in range(200):  # 20 s at 10 Hz, 0.1 mm of noise
        t = k / 10
        p.add(t, mav2.QDD_STATE_IN_CONTACT, 5.0, breathing(t) + 0.1 * rng.standard_normal())
    got = p.predict(19.9 + 30.0)
    assert got is not None and got.horizon_s == 30.0
    assert got.force_n == 5.0  # the setpoint, held in contact
    assert abs(got.period_s - PERIOD_S) < 0.05
    assert abs(got.position_mm - breathing(49.9)) < 0.5


def test_no_prediction_out_of_contact_or_without_a_rhythm() -> None:
    p = Predictor()
    for k in range(100):
        p.add(k / 10, mav2.QDD_STATE_STANDBY, 5.0, breathing(k / 10))
    standby = p.predict(40.0)
    assert standby is not None and math.isnan(standby.force_n)
    assert math.isnan(standby.position_mm)
    walk = Predictor()
    x = np.cumsum(np.random.default_rng(2).standard_normal(200))  # no breathing in it
    for k, v in enumerate(x):
        walk.add(k / 10, mav2.QDD_STATE_IN_CONTACT, 5.0, float(v))
    got = walk.predict(50.0)
    assert got is not None and got.force_n == 5.0 and math.isnan(got.position_mm)


def test_the_view_marks_the_prediction_apart_from_the_measured_figures() -> None:
    view = DeviceView("far")
    for k in range(120):  # high-latency summaries, each known 30 s before it arrived
        t = k / 4
        msg = high_latency(t, state=mav2.QDD_STATE_IN_CONTACT, fault_flags=0,
                           force_setpoint=5.0, force_mean=4.9, force_max=5.2,
                           position_mm=breathing(t), temperature_c=25.0, events=0,
                           last_event_seq=1)
        view.update(Received("far", "telemetry", "k", msg, t=t + 30.0, delay_s=30.0))
    now = 29.75 + 30.0
    line = view.line(now)
    assert "(30 s old) predicted now: F= 5.00 N x=" in line
    doc = view.as_json(now)
    predicted = doc["predicted"]
    assert isinstance(predicted, dict) and predicted["horizon_s"] == 30.0
    assert abs(float(predicted["position_mm"]) - breathing(now)) < 0.5
    assert doc["position_mm"] != predicted["position_mm"]  # the measured one stays
