"""``qdd rig run``: the paper's profiles through the platform driver on a virtual AK80-9."""

from __future__ import annotations

import json
import threading
import uuid
from pathlib import Path

import pytest

from qdd_appliance import protocol
from qdd_appliance.app.platformrun import make_profile, refusals, run_rig
from qdd_appliance.config.app import load_config
from qdd_appliance.errors import ConfigError
from qdd_appliance.hardware.bus import BusConfig, open_bus, recv_frame, send_frame
from qdd_appliance.hardware.platform import PlatformSettings
from qdd_appliance.protocol.profiles import load_profile

from .clirun import ROOT, qdd

SIM = ROOT / "configs/sim.toml"
ZERO = protocol.make_zero_current(load_profile("ak80-9-servo"), 105)


@pytest.mark.parametrize(("spec", "cycles", "samples", "rms_below"),
                         [("breathing", 1, 2055, 2.0), ("sudden", 2, 1500, 8.0)])
def test_rig_run_reports_tracking(spec: str, cycles: int, samples: int,
                                  rms_below: float) -> None:
    r = qdd("rig", "run", "--profile", spec, "--cycles", str(cycles), "--lockstep", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["samples"] == samples and not out["stopped"]
    assert 0.0 < out["rms_mm"] < rms_below
    assert out["max_mm"] >= out["rms_mm"]
    assert out["last_command"] == str(ZERO)  # ends at zero current


def test_rig_run_homes_at_the_low_end_when_configured() -> None:
    r = qdd("rig", "run", "--profile", "breathing", "--lockstep", "--json",
            "--set", "platform.homing=low-end", "--set", "platform.home_speed_mm_s=20")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["samples"] == 2055 and 0.0 < out["rms_mm"] < 2.0


def test_a_csv_profile_is_played(tmp_path: Path) -> None:
    csv = tmp_path / "ramp.csv"
    csv.write_text("t_s,position_mm\n0,0\n1,5\n2,5\n3,0\n")
    r = qdd("rig", "run", "--profile", str(csv), "--lockstep")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ramp.csv: 1 cycle(s), 3.00 s, 1500 samples")


def test_a_profile_past_the_soft_limits_is_refused_before_anything_moves(
        tmp_path: Path) -> None:
    r = qdd("rig", "run", "--profile", "sudden", "--lockstep", "--set", "platform.max_mm=15")
    assert r.returncode == 2
    assert "refused (nothing moved)" in r.stderr and "above platform.max_mm 15" in r.stderr
    csv = tmp_path / "deep.csv"
    csv.write_text("0,0\n1,-20\n2,30\n")
    r = qdd("rig", "run", "--profile", str(csv), "--lockstep")
    assert r.returncode == 2
    assert "below platform.min_mm -15" in r.stderr and "above platform.max_mm 25" in r.stderr
    assert "starts at" not in r.stderr


def test_a_clashing_id_or_a_bad_profile_name_exits_2() -> None:
    r = qdd("rig", "run", "--profile", "breathing", "--lockstep", "--set", "platform.id=104")
    assert r.returncode == 2 and "platform.id" in r.stderr and "clashes" in r.stderr
    r = qdd("rig", "run", "--profile", "nosuch", "--lockstep")
    assert r.returncode == 2 and "neither breathing, sudden nor a CSV" in r.stderr


def test_on_the_device_the_platform_must_be_enabled() -> None:
    r = qdd("rig", "run", "--profile", "breathing", "-c", "configs/pi.toml")
    assert r.returncode == 2 and "platform.enabled" in r.stderr


def test_refusals_name_a_start_away_from_home_and_an_unrepeatable_cycle(
        tmp_path: Path) -> None:
    csv = tmp_path / "off.csv"
    csv.write_text("0,3\n1,5\n")
    got = refusals(make_profile(str(csv), 2), PlatformSettings())
    assert any("starts at 3.00 mm" in g for g in got)
    assert any("cannot repeat" in g for g in got)
    with pytest.raises(ConfigError, match="--cycles"):
        make_profile("breathing", 0)


def test_a_stop_ends_the_run_at_zero_current() -> None:
    stop = threading.Event()
    stop.set()
    result = run_rig(load_config(SIM, env={}), "breathing", 1, lockstep=True, stop=stop)
    assert result.stopped and result.samples == 0
    assert result.last_command == ZERO


def test_rig_run_in_real_time_beside_the_plant_thread() -> None:
    # real time: a busy host may delay the plant thread, so a generous status timeout
    r = qdd("rig", "run", "--profile", "sudden", "--json",
            "--set", "platform.status_timeout_s=1.0")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["samples"] == 750 and out["last_command"] == str(ZERO)


def test_on_the_device_bus_rig_run_refuses_when_another_sender_commands_it() -> None:
    """The device path (sim off, the configured bus: here a virtual channel), with another
    sender commanding the platform's id, as a second rig run would: refused, exit 1."""
    channel = f"dev-{uuid.uuid4().hex}"
    other = open_bus(BusConfig("virtual", channel))
    seen = open_bus(BusConfig("virtual", channel))
    done = threading.Event()

    def commander() -> None:
        while not done.wait(0.005):  # pacing: a 200 Hz commander
            send_frame(other, protocol.make_position(load_profile("ak80-9-servo"), 105, 0.0))

    thread = threading.Thread(target=commander, daemon=True)
    thread.start()
    try:
        r = qdd("rig", "run", "--profile", "breathing", "--set", "sim.enabled=false",
                "--set", "platform.enabled=true", "--set", f"bus.channel={channel}")
    finally:
        done.set()
        thread.join(timeout=5.0)
    try:
        assert r.returncode == 1, r.stderr
        assert "another process commands motor 105" in r.stderr
        # the refused run sent one frame only, on the way out: zero current
        ours = [f for f in iter(lambda: recv_frame(seen, 0.0), None) if f[0] == ZERO]
        assert len(ours) == 1
    finally:
        other.shutdown()
        seen.shutdown()
