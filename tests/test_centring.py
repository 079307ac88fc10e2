"""Travel centring: the pure policy (hysteresis, sign, urgency, rate limit), its config
section, the simulated arm, and a short lockstep run where the probe works near the far
end of its travel until the arm, honouring the requests, brings it back."""

from __future__ import annotations

import itertools
import json
import math
import threading
from dataclasses import replace

import pytest

from qdd_appliance.app.rig import configured_rig
from qdd_appliance.config.app import ConfigProblems, load_config, parse_config
from qdd_appliance.control.centring import (
    URGENCY_ADVISORY,
    URGENCY_NONE,
    URGENCY_URGENT,
    CentringParams,
    CentringPolicy,
    CentringRequest,
)
from qdd_appliance.plant.centringarm import CentringArm, CentringArmParams
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.plant.physics import Physics
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.safety.states import State

from .clirun import qdd

P = CentringParams(enabled=True, travel_m=0.049, band_m=0.010, clear_m=0.004,
                   urgent_m=0.004, tau_s=0.5, settle_s=0.0, rate_hz=5.0, update_hz=50.0)


def _run(policy: CentringPolicy, xs: list[float], t0: float = 0.0,
         dt: float = 0.02) -> list[CentringRequest]:
    out = []
    for n, x in enumerate(xs):
        r = policy.step(t0 + n * dt, x)
        if r is not None:
            out.append(r)
    return out


def test_quiet_about_mid_travel_and_signed_toward_the_far_end() -> None:
    pol = CentringPolicy(P)
    assert _run(pol, [0.0245 + 0.008 * (-1) ** n for n in range(100)]) == []  # inside band
    got = _run(pol, [0.042] * 150, t0=2.0)  # 7 mm from the far end: inside the band
    assert got and all(r.urgency == URGENCY_ADVISORY for r in got)
    assert all(r.distance_m >= 0.0 for r in got)  # toward the tissue: the probe is extended
    assert max(r.distance_m for r in got) > 0.005  # as the mean comes this way
    assert all(b.seq - a.seq in (0, 1) for a, b in itertools.pairwise(got))


def test_near_end_asks_away_from_the_tissue_and_urgently_near_the_stop() -> None:
    pol = CentringPolicy(P)
    got = _run(pol, [0.003] * 30)
    assert got[0].urgency == URGENCY_URGENT and got[0].distance_m < 0.0
    assert got[0].distance_m == pytest.approx(0.003 - 0.0245)
    assert got[0].position_m == 0.003 and got[0].travel_m == 0.049


def test_rate_limited_while_active() -> None:
    pol = CentringPolicy(P)
    got = _run(pol, [0.042] * 100)  # 2 s at 50 Hz, held there: active throughout
    times = [r.t for r in got]
    assert all(b - a >= 0.2 - 1e-9 for a, b in itertools.pairwise(times))  # <= 5 Hz
    assert 9 <= len(got) <= 11 and [r.seq for r in got] == list(range(1, len(got) + 1))


def test_an_arm_that_honours_the_requests_is_not_asked_twice() -> None:
    """Closed loop with an ideal arm (no delay, 10 mm/s to where it was asked): the probe
    sits 17.5 mm beyond the centre; the arm ends there without chasing the mean's lag."""
    pol = CentringPolicy(replace(P, tau_s=1.0, arm_speed_m_s=0.01))
    arm, target, asked, last = 0.0, 0.0, 0.0, None
    for n in range(600):  # 12 s
        t = n * 0.02
        arm += max(-0.0002, min(0.0002, target - arm))
        r = pol.step(t, 0.042 - arm)
        if r is not None:
            target, last = arm + r.distance_m, r
            asked = max(asked, target)
    assert last is not None and last.urgency == URGENCY_NONE
    assert abs(arm - 0.0175) < P.clear_m + 1e-3
    # without the arm's unseen motion taken off, it was sent to 25.4 mm
    assert asked < 0.0175 + 1e-3, f"asked the arm to {asked * 1e3:.1f} mm"


def test_hysteresis_and_one_cleared_message() -> None:
    pol = CentringPolicy(P)
    assert _run(pol, [0.042] * 50)
    # back inside the band but the mean is still off: no clearing yet
    assert all(r.urgency != URGENCY_NONE for r in _run(pol, [0.030] * 5, t0=1.0))
    cleared = [r for r in _run(pol, [0.0245] * 200, t0=1.1) if r.urgency == URGENCY_NONE]
    assert len(cleared) == 1 and cleared[0].distance_m == 0.0
    assert not pol.active
    assert _run(pol, [0.0245] * 50, t0=5.1) == []  # and quiet after it


def test_an_urgency_change_is_published_at_once() -> None:
    pol = CentringPolicy(P)
    first = pol.step(0.0, 0.040)
    assert first is not None and first.urgency == URGENCY_ADVISORY
    assert pol.step(0.02, 0.040) is None  # rate-limited
    urgent = pol.step(0.04, 0.046)
    assert urgent is not None and urgent.urgency == URGENCY_URGENT and urgent.seq == 2


def test_leaving_contact_clears_an_episode() -> None:
    pol = CentringPolicy(P)
    assert pol.step(0.0, 0.045) is not None
    cleared = pol.step(0.02, 0.0, engaged=False)
    assert cleared is not None and cleared.urgency == URGENCY_NONE
    assert pol.step(0.04, 0.0, engaged=False) is None  # retracted in STANDBY: nothing asked


@pytest.mark.parametrize(("key", "value", "named"), [
    ("band_m", 0.03, "centring.band_m"), ("rate_hz", -1.0, "centring.rate_hz"),
    ("urgent_m", 0.02, "centring.urgent_m"), ("bandwidth", 1.0, "centring.bandwidth"),
    ("centre_m", 0.06, "centring.centre_m")])
def test_a_bad_key_is_named(key: str, value: float, named: str) -> None:
    with pytest.raises(ConfigProblems, match=named.replace(".", r"\.")):
        parse_config({"centring": {"enabled": True, key: value}}, source="t")


def test_the_arm_moves_by_the_request_at_its_speed_after_its_delay() -> None:
    arm = CentringArm(CentringArmParams(delay_s=0.1, bandwidth_hz=2.0, max_speed_m_s=0.01))
    arm.request(0.0, 1, 0.005, URGENCY_ADVISORY)
    arm.request(0.2, 1, 0.005, URGENCY_ADVISORY)  # a repeat: not acted on again
    arm.advance(0.1)
    assert arm.offset_m == 0.0  # not before its delay
    arm.advance(0.35)
    assert 0.0 < arm.offset_m < 0.0025 + 1e-9  # at most 10 mm/s
    arm.advance(3.0)
    assert arm.offset_m == pytest.approx(0.005, abs=1e-4) and arm.requests == 1
    arm.request(3.0, 2, -0.002, URGENCY_ADVISORY)
    arm.request(3.1, 3, 0.0, URGENCY_NONE)  # cleared: it holds where it is then
    arm.advance(6.0)
    assert 0.003 < arm.offset_m < 0.005


def test_lockstep_the_arm_brings_a_probe_near_its_end_back_and_the_request_clears() -> None:
    cfg = load_config("configs/sim.toml")
    # the tissue 8 mm away: at 5 N the probe holds at ~23 mm, inside this 25 mm band of
    # a 60 mm travel centred at 27.5 mm; the arm must take the end-effector ~4 mm back
    cen = replace(cfg.centring, enabled=True, travel_m=0.06, band_m=0.025, clear_m=0.002,
                  centre_m=0.0275, tau_s=0.2, settle_s=0.3)
    cfg = replace(cfg, centring=cen,
                  sim=replace(cfg.sim, motion="none",
                              params=replace(cfg.sim.params, surface_m=0.008)))
    with configured_rig(cfg, load_profile(cfg.motor.profile), prefix="cen") as rig:
        app = rig.appliance(cfg)
        assert app.centring is not None and rig.plant.arm is not None
        got: list[CentringRequest] = []
        app.centring.listeners.append(got.append)
        stop = threading.Event()

        def on_tick(t: float) -> None:
            if got and got[-1].urgency == URGENCY_NONE:
                stop.set()

        app.run(stop, duration_s=4.0, on_tick=on_tick)
        arm = rig.plant.arm
    assert got, "no centring request"
    assert got[0].urgency == URGENCY_ADVISORY and got[0].position_m < 0.025
    assert all(r.distance_m <= 0.0 for r in got) and got[0].distance_m < -3e-3
    assert got[-1].urgency == URGENCY_NONE, [(r.t, r.distance_m) for r in got]
    assert got[-1].position_m > 0.025  # out of the band again, toward the centre
    assert arm.offset_m < -3e-3  # the base went back, away from the tissue
    assert app.machine.events[-1].to_state in (State.STANDBY, State.RELEASING)
    assert app.motor.last_command is not None
    assert app.motor.last_command.data == b"\x00\x00\x00\x00"


def test_no_request_while_the_contact_settles() -> None:
    pol = CentringPolicy(replace(P, settle_s=0.5))
    assert _run(pol, [0.045] * 20) == []  # 0.4 s into the contact
    assert _run(pol, [0.045] * 10, t0=0.4)  # then it asks


def test_bench_force_centring_prints_its_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI's wiring (the trials themselves take minutes: docs/benchmarks.md)."""
    from qdd_appliance.bench import centring as bench

    row = bench.CentringRow("soft breathing", True, 15.0, 1, 0.2, 14.4, 15.7, 0.0, 0.0,
                            18.4, 48.9, 42, ["duration reached"])
    seen: list[int] = []

    def fake(cfg: object, profile: object, *, trials: int = 1,
             progress: object = None) -> list[bench.CentringRow]:
        seen.append(trials)
        return [row]

    monkeypatch.setattr(bench, "run_centring", fake)
    ran = qdd("bench", "force", "--centring", "--trials", "2", "--json")
    assert ran.returncode == 0, ran.stderr
    doc = json.loads(ran.stdout)
    assert seen == [2] and doc["trials"] == 2
    assert doc["centring"] == [row.as_json()] and "cases" not in doc
    table = qdd("bench", "force", "--centring", "--trials", "1")
    assert "soft breathing" in table.stdout and "18.4-48.9" in table.stdout


def test_the_base_offset_brings_the_tissue_closer() -> None:
    ph = Physics(PlantParams(surface_m=0.010, platform_lead_m=0.0))
    f0, surface = ph.contact_force(0.015, 0.0, 0.0)
    ph.base_offset_m = 0.002  # the arm moved the base 2 mm toward the tissue
    f1, same = ph.contact_force(0.015, 0.0, 0.0)
    ph.base_offset_m = 0.0
    f2, _ = ph.contact_force(0.017, 0.0, 0.0)  # as if the probe were 2 mm further out
    assert same == surface and f1 == pytest.approx(f2) and f1 > f0 > 0.0


def test_a_centred_but_wide_stroke_asks_nothing() -> None:
    """Breathing (14.6 per minute) that swings the probe into the band at both ends about
    the centre: the arm could not help, so nothing is asked."""
    p = replace(P, band_m=0.012, tau_s=3.0)  # the mean's ripple: 2.8 mm, inside clear_m
    pol = CentringPolicy(p)
    w = 2 * math.pi * 14.6 / 60
    swing = [0.0245 + 0.013 * math.sin(w * n * 0.02) for n in range(500)]
    assert min(swing) < p.band_m and max(swing) > p.travel_m - p.band_m
    assert _run(pol, swing) == []
