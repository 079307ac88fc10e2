"""The sensorless twin held still (issue 15's link-oversized row): while the encoder
stands still the gearbox sticks and current and encoder cannot see the force, so the
twin holds its estimate instead of walking away from it (it tripped FT_DISAGREE on a
healthy FT300 in a still hold at 5 N); moving, it follows the force again."""

from __future__ import annotations

import math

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
