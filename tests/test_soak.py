"""The soak (bench/soak.py): a short one in the suite, and its checks shown to bite."""

from __future__ import annotations

import json
from typing import Any

from qdd_appliance.bench.soak import FaultKind, SoakReport, check_event_log, run_soak
from qdd_appliance.cli.common import load
from qdd_appliance.plant.sim import VirtualPlant
from qdd_appliance.protocol.profiles import FirmwareProfile
from qdd_appliance.safety.faults import Fault, Trip
from qdd_appliance.safety.machine import SafetyMachine
from qdd_appliance.safety.states import Event, State

from .clirun import qdd


def test_short_soak_holds_every_invariant() -> None:
    """21.6 simulated s, a fault about every 6 s: every one detected, reset and resumed;
    every command answered; the event log complete."""
    r = qdd("bench", "soak", "--json", "--hours", "0.006", "--fault-every", "6",
            "--command-every", "1.5", "--seed", "3")
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout)
    assert out["passed"] and out["violations"] == 0, out["findings"]
    assert out["faults_total"] >= 2
    assert out["faults_detected"] == out["faults_total"] == out["resets"]
    assert out["verdicts"] == out["commands"] > 5
    assert out["refused"] >= 1  # the script sends commands that must be refused
    assert out["contact_share"] > 0.3  # a fault every ~6 s, ~4 s to recover
    assert out["event_log_complete"] and out["events"] > 4 * out["faults_total"]
    assert out["max_true_force_n"] < 15.0


def _harmless(profile: FirmwareProfile, line: Any) -> list[FaultKind]:
    """A "fault" the appliance rightly ignores (one FT300 spike), declared as one that
    must latch FT_DROPOUT: the soak must report it undetected."""

    def inject(app: object, plant: VirtualPlant) -> None:
        plant.faults.ft_spike_n, plant.faults.ft_spike_samples = 8.0, 1

    def clear(app: object, plant: VirtualPlant) -> None:
        plant.faults.clear()

    return [FaultKind("one-spike", Fault.FT_DROPOUT, inject, clear)]


def test_an_undetected_fault_is_a_violation() -> None:
    cfg, profile = load("configs/sim.toml", ())
    report = run_soak(cfg, profile, seconds=8.0, seed=1, fault_every_s=3.0,
                      command_every_s=100.0, kinds=_harmless)
    assert not report.passed
    assert report.faults_injected.get("one-spike", 0) >= 1
    assert report.faults_detected == 0
    assert any("one-spike not detected" in f for f in report.findings), report.findings


def _events() -> list[Event]:
    m = SafetyMachine()
    events: list[Event] = []
    m.listeners.append(events.append)
    m.booted(0.0, None)
    m.arm(1.0)
    m.contact(2.0, 1.0)
    m.trip(Trip(Fault.STATUS_TIMEOUT, "no status"), 3.0)
    m.reset(4.0, None)
    return events


def test_a_complete_event_log_passes() -> None:
    events = _events()
    report = SoakReport(simulated_s=5.0)
    check_event_log(events, [State.BOOT, State.STANDBY, State.IN_CONTACT, State.FAULT,
                             State.STANDBY], report, 1, [Fault.STATUS_TIMEOUT])
    assert report.event_log_complete and report.violations == 0, report.findings


def test_a_lost_event_is_found() -> None:
    events = _events()
    del events[2]  # ARMED -> IN_CONTACT never reached the log
    report = SoakReport(simulated_s=5.0)
    check_event_log(events, [State.BOOT, State.STANDBY, State.FAULT], report, 1,
                    [Fault.STATUS_TIMEOUT])
    assert not report.event_log_complete
    assert any("jumps" in f for f in report.findings)
    assert any("starts in" in f for f in report.findings)


def test_a_reset_missing_from_the_log_is_found() -> None:
    events = _events()[:-1]  # the reset was accepted but never logged
    report = SoakReport(simulated_s=5.0)
    check_event_log(events, [State.BOOT], report, 1, [Fault.STATUS_TIMEOUT])
    assert not report.event_log_complete
    assert any("resets accepted" in f for f in report.findings)
