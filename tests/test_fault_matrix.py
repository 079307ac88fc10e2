"""Every row of the fault-injection matrix passes (bounds in docs/safety.md), and random
sequences of faults never leave the motor energised in FAULT or STANDBY."""

from __future__ import annotations

import threading

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.bench.faults import fault_config, rows, run_row
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.states import State

CFG = load_config("configs/sim.toml", env={})
PROFILE = load_profile(CFG.motor.profile)
ROWS = rows(CFG, PROFILE)
KNOWN_FAILING: dict[str, str] = {}  # row name -> why (an xfail that must not pass)


@pytest.mark.parametrize("row", [
    pytest.param(r, id=r.name, marks=[pytest.mark.xfail(reason=KNOWN_FAILING[r.name],
                                                        strict=True)]
                 if r.name in KNOWN_FAILING else []) for r in ROWS])
def test_fault_row_passes(row: object) -> None:
    result = run_row(CFG, PROFILE, row)  # type: ignore[arg-type]
    assert result.passed, result.why


def test_every_motor_error_code_has_a_row() -> None:
    names = {r.name for r in ROWS}
    assert {f"motor-error-{c}" for c in PROFILE.error_codes if c} <= names


HOOKS = st.sampled_from([
    ("silent", True), ("drop_rx_fraction", 0.2), ("drop_tx_fraction", 0.2),
    ("reply_delay_s", 0.06), ("error_code", 1), ("encoder_glitch_frames", 4),
    ("ft_dropout", True), ("ft_spike_n", 25.0), ("ft_nan_samples", 30),
    ("freeze_status", True), ("clear", None), ("estop", None), ("link", None),
])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(0.0, 1.2), HOOKS), min_size=1, max_size=5))
def test_random_fault_sequences_never_energise_fault_or_standby(
        faults: list[tuple[float, tuple[str, object]]]) -> None:
    cfg = fault_config(CFG)
    with configured_rig(cfg, PROFILE, motion="none", seed=3, prefix="hyp") as rig:
        plant, app = rig.plant, rig.appliance(cfg)
        app.exit_on_fault = False  # keep running through faults, as a linked service does
        plan = sorted(faults, key=lambda f: f[0])
        hot: list[tuple[float, str, float]] = []
        stop = threading.Event()
        t0 = 1.5  # about half a second into contact

        def on_tick(now: float) -> None:
            while plan and now >= t0 + plan[0][0]:
                _, (name, value) = plan.pop(0)
                if name == "clear":
                    plant.faults.clear()
                elif name == "estop":
                    app.submit("estop")
                elif name == "link":
                    app.link_ok = False
                elif name == "ft_spike_n":
                    plant.faults.ft_spike_n, plant.faults.ft_spike_samples = 25.0, 3
                else:
                    setattr(plant.faults, name, value)
            if app.state in (State.FAULT, State.STANDBY) and app.sent_a != 0.0:
                hot.append((now, app.state.name, app.sent_a))
            if now > t0 + 1.6:
                stop.set()

        app.run(stop, on_tick=on_tick)
        assert not hot, hot[:5]
        assert app.motor.last_command_current_a in (0.0, None) or app.motor.bus is None


def test_a_link_lost_and_back_between_two_ticks_still_releases() -> None:
    """A link service closed and another attached between two ticks (a restart) writes
    link_ok False, then True: the tick must act on that loss all the same."""
    cfg = fault_config(CFG)
    with configured_rig(cfg, PROFILE, motion="none", seed=3, prefix="blip") as rig:
        app = rig.appliance(cfg)
        app.exit_on_fault = False
        stop = threading.Event()
        seen: dict[str, float] = {}

        def on_tick(now: float) -> None:
            if "blip" not in seen and app.state is State.IN_CONTACT \
                    and now - app.machine.since > 0.3:
                seen["blip"] = now
                app.link_ok = False  # the old service closes...
                app.link_ok = True  # ...and the new one attaches, before the next tick
            elif "blip" in seen and app.state is not State.IN_CONTACT and "left" not in seen:
                seen["left"] = now
            if now > 4.0 or (seen.get("left", 0.0) and now > seen["left"] + 0.5):
                stop.set()

        app.run(stop, on_tick=on_tick)
        assert "blip" in seen, "never in contact"
        assert "left" in seen and seen["left"] - seen["blip"] < 0.01, seen
        assert app.state in (State.RELEASING, State.STANDBY), app.state
        assert app.link_drops == 1
