"""The sensorless twin held still (issue 15's link-oversized row): while the encoder
stands still the gearbox sticks and current and encoder cannot see the force, so the
twin holds its estimate instead of walking away from it (it tripped FT_DISAGREE on a
healthy FT300 in a still hold at 5 N); moving, it follows the force again; and through
the stick-slip of a long hold its friction stops the motor instead of chattering around
it (estimation/twin.py)."""

from __future__ import annotations

import math
import threading
from dataclasses import replace

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.config.app import load_config
from qdd_appliance.estimation.twin import STILL_S, SensorlessTwin
from qdd_appliance.protocol.profiles import load_profile

CFG = load_config("configs/sim.toml", env={})
PROFILE = load_profile(CFG.motor.profile)
STEP_S = 0.002  # the twin's step at 1 kHz


def _twin() -> SensorlessTwin:
    with configured_rig(CFG, PROFILE, motion="none") as sim:
        app = sim.appliance(CFG)
    est = app.estimator
    twin = SensorlessTwin(app.model, est.belt, est.tuning)
    twin.prepare(STEP_S)
    return twin


def _run(twin: SensorlessTwin, x: float, speed_m_s: float, steps: int,
         status_speed_m_s: float | None = None) -> float:
    """Step the twin with a wandering current (0.2-0.8 A), the encoder moving at
    ``speed_m_s`` from ``x`` (its status speed ``status_speed_m_s``, default the same);
    returns where the encoder ends."""
    v = speed_m_s if status_speed_m_s is None else status_speed_m_s
    for k in range(steps):
        current = 0.5 + 0.3 * math.sin(0.05 * k)
        x += speed_m_s * STEP_S
        twin.predict(current, STEP_S, x, v, current)
        twin.correct(STEP_S / 2)
    return x


def test_the_twin_holds_its_estimate_while_the_encoder_stands_still() -> None:
    twin = _twin()
    x = _run(twin, 0.027, 0.01, 200)  # sliding: the twin follows the force
    x = _run(twin, x, 0.0, round(STILL_S / STEP_S) + 1)  # the encoder stops
    before = twin.force_n
    assert math.isfinite(before)
    # 2 s more, its speed state fed 3 mm/s of status noise: it walked by tens of newtons
    _run(twin, x, 0.0, 1000, status_speed_m_s=0.003)
    assert twin.force_n == before


def test_the_twin_steps_again_once_the_encoder_moves() -> None:
    twin = _twin()
    x = _run(twin, 0.027, 0.0, 200)  # still from the start: nothing learnt yet
    held = twin.force_n
    _run(twin, x, 0.01, 50)
    assert twin.force_n != held


def test_the_twin_keeps_to_the_ft300_through_the_stick_slip_of_a_hold() -> None:
    """Held at 5 N in the link rows' rig (no motion: the tissue relaxes and the probe
    creeps in by slides of one encoder count), the twin's speed chattered around the
    stuck motor and its contact force took the static friction: 4.9 N above the FT300
    within 5 s (it passed the 6.25 N allowance in longer holds); now 1.7 N."""
    cfg = replace(CFG, control=replace(CFG.control, auto_arm=False, force_n=5.0),
                  sim=replace(CFG.sim, params=replace(CFG.sim.params, surface_m=0.010)))
    worst = [-math.inf]
    with configured_rig(cfg, PROFILE, motion="none", seed=1, prefix="twin") as sim:
        app = sim.appliance(cfg)
        contact, armed = [math.inf], [False]

        def on_tick(t: float) -> None:
            if t >= 0.3 and not armed[0]:
                app.submit("arm")
                armed[0] = True
            r = app.record
            if r is None or app.state.name != "IN_CONTACT":
                return
            contact[0] = min(contact[0], t)
            if t - contact[0] > 0.3:  # past the contact transient, as the check
                worst[0] = max(worst[0], r.model_force_n - r.ft_latest_n)

        app.run(threading.Event(), duration_s=5.0, on_tick=on_tick)
    assert math.isfinite(contact[0]) and contact[0] < 2.5  # in contact for most of it
    assert worst[0] < 3.0, f"the twin read {worst[0]:.2f} N above the FT300"
