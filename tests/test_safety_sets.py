"""Safety thresholds set at run time are checked as a set, each above a floor, and a
loosening is logged loudly and reverted at restart (issue 15's red team: with every
value inside its own bounds, a dead FT300 let the force reach 18.96 N)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from qdd_appliance.app.rig import LockstepRig, lockstep_rig
from qdd_appliance.appliance.core import Appliance
from qdd_appliance.config.app import load_config, with_persisted
from qdd_appliance.config.persisted import ParamStore
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.limits import RUNTIME_LOOSEST, SafetyConfig, looser, set_problems
from qdd_appliance.safety.machine import Verdict

CFG = load_config("configs/sim.toml")
PROFILE = load_profile(CFG.motor.profile)
#: the red team's set: each inside its own bounds
RED_TEAM = [("safety.force_limit_n", 20.0), ("safety.ft_disagree_n", 20.0),
            ("safety.ft_disagree_s", 2.0), ("safety.tissue_stiffness_max_n_per_m", 100.0),
            ("safety.force_guard_band_n", 0.0), ("safety.force_rate_limit_n_s", 2000.0),
            ("safety.travel_max_m", 0.052)]


@pytest.fixture
def app() -> Iterator[Appliance]:
    rig: LockstepRig = lockstep_rig(PROFILE, CFG.motor.motor_id, lambda bus: VirtualPlant(
        bus, PROFILE, motor_id=CFG.motor.motor_id, params=CFG.sim.params), prefix="sets")
    try:
        a = rig.appliance(CFG)
        a.boot()
        yield a
    finally:
        rig.close()


def _set(app: Appliance, key: str, value: float) -> Verdict:
    got: list[Verdict] = []
    app.submit_param(key, value, got.append)
    app.cycle(app.clock.now() + 0.001, 0.001)
    assert len(got) == 1
    return got[0]


def test_the_red_teams_set_is_refused_past_each_floor(app: Appliance) -> None:
    verdicts = {key: _set(app, key, value) for key, value in RED_TEAM}
    for key in ("safety.force_limit_n", "safety.ft_disagree_n", "safety.ft_disagree_s",
                "safety.tissue_stiffness_max_n_per_m", "safety.force_guard_band_n",
                "safety.force_rate_limit_n_s"):
        v = verdicts[key]
        assert not v.accepted, key
        assert key in v.reason and "floor" in v.reason
    s = app.cfg.safety
    assert s.ft_disagree_n == CFG.safety.ft_disagree_n
    assert s.tissue_stiffness_max_n_per_m == CFG.safety.tissue_stiffness_max_n_per_m
    assert s.force_limit_n == CFG.safety.force_limit_n  # above 15 N: the config file only
    # the soft travel may go to the rail's end, but loudly
    assert verdicts["safety.travel_max_m"].accepted
    assert "LOOSENED" in verdicts["safety.travel_max_m"].reason
    assert any("LOOSENED" in ev.cause for ev in app.machine.events)


def test_a_threshold_is_checked_against_the_others(app: Appliance) -> None:
    """Lowering the force limit under twice the FT300 allowance would blind the doubt."""
    v = _set(app, "safety.force_limit_n", 8.0)
    assert not v.accepted
    assert "ft_disagree_n" in v.reason and "half the force limit" in v.reason
    assert app.cfg.safety.force_limit_n == CFG.safety.force_limit_n


def test_a_tightening_is_quiet(app: Appliance) -> None:
    v = _set(app, "safety.ft_disagree_n", 3.0)
    assert v.accepted and "LOOSENED" not in v.reason
    assert app.cfg.safety.ft_disagree_n == 3.0


def test_defaults_pass_their_own_set_checks() -> None:
    assert set_problems(SafetyConfig()) == {}
    d = SafetyConfig()
    for key, floor in RUNTIME_LOOSEST.items():
        assert not looser(key, float(getattr(d, key)), floor), key  # defaults inside


def test_a_loosening_persisted_over_the_link_is_reverted_at_restart(tmp_path: Path) -> None:
    store_path = tmp_path / "params.toml"
    store = ParamStore(store_path)
    store.set("safety.force_limit_n", 18.0)  # looser than the file's 15 (set by hand)
    store.set("safety.ft_dropout_s", 0.1)  # tighter than the file's 0.16: kept
    said: list[str] = []
    cfg = with_persisted("configs/sim.toml", say=said.append,
                         overrides=[f"link.params_path={store_path}"])
    assert cfg.safety.force_limit_n == CFG.safety.force_limit_n
    assert cfg.safety.ft_dropout_s == 0.1
    assert any("reverted safety.force_limit_n" in s for s in said), said
