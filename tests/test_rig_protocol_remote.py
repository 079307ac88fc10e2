"""``qdd rig protocol --remote``'s sequence, against a stand-in for the running appliance
(what it is told, what it reports) and the virtual AK80-9 platform in lockstep: the
commands each trial sends, the recordings, the FT300 metrics from telemetry, a trip, an
error, and every exit at release + disarm with the platform at zero current."""

from __future__ import annotations

import contextlib
import json
import math
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from qdd_appliance import protocol
from qdd_appliance.app import platformrun
from qdd_appliance.app.platformrun import make_profile
from qdd_appliance.app.recording import read_state
from qdd_appliance.bench import protocolremote
from qdd_appliance.bench.protocol import ProtocolSpec
from qdd_appliance.bench.protocolremote import RemoteTiming, Telemetry, run_remote_protocol
from qdd_appliance.config.app import load_config
from qdd_appliance.errors import ConfigError, LinkError
from qdd_appliance.hardware.platform import TissuePlatform
from qdd_appliance.protocol.profiles import load_profile

from .clirun import ROOT

CFG = load_config(str(ROOT / "configs/sim.toml"))
ZERO = protocol.make_zero_current(load_profile("ak80-9-servo"), 105)
TIMING = RemoteTiming(contact_timeout_s=2.0, settle_s=0.2, standby_timeout_s=1.0)


def short(_: str) -> platformrun.PositionProfile:
    return make_profile("sudden", 1)  # 1.5 s: the breathing's 8.2 s is not the point here


class FakeAppliance:
    """Arms on ``arm``, touches after ``touch`` looks, holds ``force_ft_n`` about the
    setpoint; FAULT after ``trip_after`` looks in contact; LinkError after ``fail_after``."""

    def __init__(self, *, touch: int = 20, trip_after: int | None = None,
                 fail_after: int | None = None, refuse_arm: int = 0) -> None:
        self.sent: list[tuple[str, float | None]] = []
        self.refuse_arm = refuse_arm  # arms refused before one is taken
        self.state, self.setpoint, self.looks, self.since = "STANDBY", 0.0, 0, 0
        self.touch, self.trip_after, self.fail_after = touch, trip_after, fail_after

    def command(self, name: str, value: float | None = None) -> str:
        self.sent.append((name, value))
        if name == "arm" and self.refuse_arm > 0:
            self.refuse_arm -= 1
            return "arm: DENIED ARM refused: FT300 silent"
        if name == "set-force":
            self.setpoint = float(value or 0.0)
        elif name == "arm" and self.state == "STANDBY":
            self.state, self.since = "ARMED", self.looks
        elif name in ("release", "disarm") and self.state != "FAULT":
            self.state, self.since = "RELEASING", self.looks
        elif name == "reset" and self.state == "FAULT":
            self.state = "STANDBY"
        return ""

    def view(self) -> Telemetry:
        self.looks += 1
        n = self.looks - self.since
        if self.fail_after is not None and self.looks > self.fail_after:
            raise LinkError("the zenoh session closed")
        if self.state == "ARMED" and n >= self.touch:
            self.state, self.since = "IN_CONTACT", self.looks
        elif self.state == "IN_CONTACT" and self.trip_after is not None and n > self.trip_after:
            self.state = "FAULT"
        elif self.state == "RELEASING" and n >= 5:
            self.state = "STANDBY"
        contact = self.state == "IN_CONTACT"
        ft = self.setpoint + 0.5 * math.sin(self.looks / 10.0) if contact else 0.0
        return Telemetry(self.state, self.setpoint, ft, ft, 20.0, 1.0, 25.0,
                         f"-> {self.state}")


@pytest.fixture
def platforms(monkeypatch: pytest.MonkeyPatch) -> list[TissuePlatform]:
    """The platform drivers the protocol opened (platform_on, kept)."""
    kept: list[TissuePlatform] = []
    real = platformrun.platform_on

    @contextlib.contextmanager
    def keeping(cfg: Any, *, lockstep: bool) -> Iterator[Any]:
        with real(cfg, lockstep=lockstep) as (platform, clock):
            kept.append(platform)
            yield platform, clock

    monkeypatch.setattr(protocolremote, "platform_on", keeping)
    return kept


def _run(fake: FakeAppliance, out: Path, **spec: Any) -> Any:
    return run_remote_protocol(
        CFG, ProtocolSpec(**{"scenarios": ("breathing",), "targets": (2.5, 5.0),
                             "trials": 1, **spec}), out,
        lambda: contextlib.nullcontext(fake), timing=TIMING, lockstep=True, profile_of=short)


def test_each_trial_arms_plays_releases_and_is_recorded(
        tmp_path: Path, platforms: list[TissuePlatform]) -> None:
    fake = FakeAppliance()
    result = _run(fake, tmp_path)
    # at the end it is in STANDBY: no second release, the disarm all the same
    assert fake.sent == [("set-force", 2.5), ("arm", None), ("release", None),
                         ("set-force", 5.0), ("arm", None), ("release", None),
                         ("disarm", None)]
    assert [(c.target_n, c.trials) for c in result.cases] == [(2.5, 1), (5.0, 1)]
    five = result.cases[1]
    assert abs(five.measured["mean_n"] - 5.0) < 0.1 and 0.2 < five.measured["rmse_n"] < 0.5
    assert math.isnan(five.rmse_n)  # no true force off the plant
    rec = tmp_path / "breathing-5N-trial1"
    cols = read_state(rec)
    assert "IN_CONTACT" in cols["phase"] and cols["setpoint_n"][-1] == 5.0
    meta = json.loads((rec / "meta.json").read_text())
    assert (meta["force_n"], meta["tripped"], meta["exit_code"]) == (5.0, False, 0)
    assert platforms[0].motor.last_command == ZERO


def test_a_trip_is_recorded_and_ends_the_protocol(tmp_path: Path,
                                                  platforms: list[TissuePlatform]) -> None:
    fake = FakeAppliance(trip_after=50)
    result = _run(fake, tmp_path)
    assert [t.tripped for t in result.trials] == [True]
    assert "tripped" in result.stopped and result.tripped
    # the FAULT is left for the operator to see (no reset); nothing energised to release
    assert fake.sent == [("set-force", 2.5), ("arm", None), ("disarm", None)]
    assert platforms[0].motor.last_command == ZERO


def test_on_trip_continue_resets_and_goes_on(tmp_path: Path,
                                             platforms: list[TissuePlatform]) -> None:
    fake = FakeAppliance(trip_after=50)
    result = _run(fake, tmp_path, on_trip="continue")
    assert [t.tripped for t in result.trials] == [True, True]
    assert fake.sent.count(("reset", None)) == 2 and not result.stopped


def test_an_error_mid_trial_still_releases_and_zeroes_the_platform(
        tmp_path: Path, platforms: list[TissuePlatform]) -> None:
    fake = FakeAppliance(fail_after=60)
    with pytest.raises(LinkError, match="zenoh session closed"):
        _run(fake, tmp_path)
    # the state unknown (the telemetry failed): release, then disarm
    assert fake.sent[-2:] == [("release", None), ("disarm", None)]
    assert platforms[0].motor.last_command == ZERO


@pytest.mark.parametrize(("spec", "says"), [
    ({"role": "paper"}, "a running appliance runs its own controller"),
    ({"targets": (5.0, 14.5)}, "14.5 N is above the force limit less its margin (14 N"),
])
def test_refused_before_anything_moves(tmp_path: Path, platforms: list[TissuePlatform],
                                       spec: dict[str, Any], says: str) -> None:
    fake = FakeAppliance()
    with pytest.raises(ConfigError, match=r"nothing ran") as err:
        _run(fake, tmp_path, **spec)
    assert says in str(err.value)
    assert fake.sent == [] and platforms == []


def test_a_refused_arm_is_tried_again_then_ends_the_protocol_with_the_reason(
        tmp_path: Path, platforms: list[TissuePlatform]) -> None:
    fake = FakeAppliance(refuse_arm=3)  # an appliance that has just started
    result = _run(fake, tmp_path, targets=(5.0,))
    assert fake.sent.count(("arm", None)) == 4 and not result.tripped
    fake = FakeAppliance(refuse_arm=1000)
    with pytest.raises(LinkError, match=r"did not take arm within 5 s: .*FT300 silent"):
        _run(fake, tmp_path / "again", targets=(5.0,))
    assert fake.sent[-1] == ("disarm", None)
    assert platforms[-1].motor.last_command == ZERO


def test_after_a_profile_that_ended_early_the_platform_goes_back_home() -> None:
    with platformrun.platform_on(CFG, lockstep=True) as (platform, clock):
        platform.home_configured()
        _, early = platformrun.play(platform, make_profile("sudden", 1), clock,
                                    each=lambda t: t < 0.74)  # near the top: a trip
        assert early and (platform.target_mm or 0.0) > 15.0
        rig = protocolremote.RemoteRig(FakeAppliance(), platform, clock)
        start = clock.now()
        rig.return_home()
        assert platform.target_mm == 0.0
        assert clock.now() - start >= 1.5  # > 15 mm at 10 mm/s: a ramp, not a jump
        assert abs(platform.position_mm(platform.update())) < 1.0


def test_a_stop_before_a_trial_arms_nothing(tmp_path: Path,
                                            platforms: list[TissuePlatform]) -> None:
    fake = FakeAppliance()
    stop = threading.Event()
    stop.set()
    result = run_remote_protocol(CFG, ProtocolSpec(("breathing",), (5.0,), 2), tmp_path,
                                 lambda: contextlib.nullcontext(fake), timing=TIMING,
                                 lockstep=True, profile_of=short, stop=stop)
    assert result.stopped == "stopped by operator" and len(result.trials) == 1
    assert fake.sent == [("disarm", None)]  # STANDBY: nothing to release
    assert platforms[0].motor.last_command == ZERO
