"""The ``qdd`` command line: in-process through click (tests/clirun.py), and in a
subprocess where the process is the point (signals)."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

import can
import pytest

from qdd_appliance import protocol
from qdd_appliance.plant.params import PlantParams
from qdd_appliance.protocol import CanFrame
from qdd_appliance.protocol.profiles import load_profile
from qdd_appliance.queues import drain

from .clirun import Ran, qdd
from .realtime import RELAXED

ROOT = Path(__file__).resolve().parent.parent
QDD = [sys.executable, "-m", "qdd_appliance"]
PROF = load_profile("ak60-6-servo")


def _qdd(*args: str) -> Ran:
    return qdd(*args)  # in-process; the signal tests below keep their own processes


def _host_commands(log: Path) -> list[CanFrame]:
    """Frames the appliance sent (servo command ids), in order, from a python-can log."""
    frames = []
    for msg in can.LogReader(str(log)):
        f = CanFrame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id)
        if f.arbitration_id >> 8 < 7:  # servo packet types 0-6 are host commands
            frames.append(f)
    return frames


def _statuses(log: Path) -> list[protocol.MotorStatus]:
    out = []
    for msg in can.LogReader(str(log)):
        if msg.arbitration_id == 0x2968:
            out.append(protocol.decode_status(
                PROF, CanFrame(msg.arbitration_id, bytes(msg.data), True)))
    return out


def test_run_lockstep_makes_contact_and_ends_at_zero(tmp_path: Path) -> None:
    log = tmp_path / "run.asc"
    r = _qdd("run", "--lockstep", "--duration", "4", "--can-log", str(log), "-q")
    assert r.returncode == 0, r.stderr
    assert "last frame on the bus: 00000168 [4] 00 00 00 00" in r.stderr
    cmds = _host_commands(log)
    assert len(cmds) > 3500  # one a tick
    last = protocol.decode_command(PROF, cmds[-1])
    assert isinstance(last, protocol.ServoCommand)
    assert last.packet is protocol.ServoPacket.CURRENT and last.value == 0.0
    # the probe travelled out to the tissue (surface at 20 mm) and pushed on it
    positions_mm = [s.position_rad * 48.25 for s in _statuses(log)]
    assert max(positions_mm) > 25.0


def _wait_for_line(stream: IO[str], text: str, timeout_s: float
                   ) -> tuple[list[str], threading.Thread, queue.SimpleQueue[str]]:
    """Lines of ``stream`` (read on a thread) up to and including one containing ``text``,
    the reader and its queue (for the rest); fails after ``timeout_s``."""
    lines: queue.SimpleQueue[str] = queue.SimpleQueue()
    reader = threading.Thread(target=lambda: [lines.put(line) for line in stream], daemon=True)
    reader.start()
    seen: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            break
        seen.append(line)
        if text in line:
            return seen, reader, lines
    pytest.fail(f"no line with {text!r} within {timeout_s:g} s: {''.join(seen)!r}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_real_time_run_at_zero_current(tmp_path: Path, sig: int) -> None:
    """The process is the point (a real signal to a real process). At 250 Hz a slow,
    loaded machine holds the loop; the signal goes once the probe is in contact."""
    log = tmp_path / "rt.asc"
    proc = subprocess.Popen([*QDD, "run", "--can-log", str(log), "-q", *RELAXED,
                             "--set", "control.rate_hz=250", "--set", "control.fallback_rates_hz=",
                             "--set", "safety.force_limit_n=19.9"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    try:
        seen, reader, rest = _wait_for_line(proc.stderr, "-> IN_CONTACT", 90.0)
    except BaseException:
        proc.kill()
        raise
    proc.send_signal(sig)
    proc.wait(timeout=30)
    reader.join(timeout=10)  # the pipe closed with the process
    err = "".join(seen + list(drain(rest)))
    assert proc.returncode == 0, repr(err)
    assert "stopped by operator" in err
    assert "rate 250 Hz" in err  # the boot says which rate it chose
    cmds = _host_commands(log)
    assert cmds, "nothing was recorded"
    assert cmds[-1] == CanFrame(0x168, b"\x00\x00\x00\x00", True)


@pytest.mark.parametrize(("old", "new", "expected"), [
    ('profile = "ak60-6-servo"', 'profile = "ak99-1-servo"',
     ["ak99-1-servo", "unknown firmware profile", "ak60-6-servo"]),  # known ones listed
    ("force_n = 5.0", "force_n = 5.0\nforce_newtons = 7.0",
     ["control.force_newtons", "unknown key"]),
    ("force_limit_n = 15.0", "force_limit_n = 25.0", ["safety.force_limit_n", "<= 20"]),
    ("travel_m = 0.052", "travel_m = 0.060", ["geometry.travel_m"]),
    ('interface = "virtual"', 'interface = "udp_multicast"', ["bus.interface"]),
])
def test_bad_config_is_refused_naming_the_key(tmp_path: Path, old: str, new: str,
                                              expected: list[str]) -> None:
    cfg = tmp_path / "bad.toml"
    text = (ROOT / "configs/sim.toml").read_text()
    assert old in text
    cfg.write_text(text.replace(old, new))
    r = _qdd("run", "--config", str(cfg), "--lockstep", "--duration", "1")
    assert r.returncode == 2, r.stderr
    for word in expected:
        assert word in r.stderr


def test_profiles_list() -> None:
    r = _qdd("profiles", "list")
    assert r.returncode == 0
    for name in ("ak60-6-servo", "ak60-6-mit-v1", "ak60-6-mit-v3", "ak80-9-servo",
                 "ak80-9-mit-v1"):
        assert name in r.stdout


def _characterize(*steps: str, sets: tuple[str, ...] = ()) -> tuple[Ran, dict[str, Any]]:
    args = [a for step in steps for a in ("--only", step)]
    r = _qdd("plant", "characterize", *args, "--json", *sets)
    return r, json.loads(r.stdout)


# one measurement a test (the backdrive push is most of the four's time), so that the
# suite's workers share them
def test_plant_characterize_backdrive_force_is_the_papers() -> None:
    r, out = _characterize("backdrive")
    assert r.returncode == 0, r.stderr
    # paper: 4.1 N to backdrive the unpowered probe
    assert out["backdrive_force_n"] == pytest.approx(4.1, rel=0.10)
    assert "force_per_amp_n_per_a" not in out and "belt_mode_hz" not in out


def test_plant_characterize_force_per_amp_is_n_kt_over_r() -> None:
    r, out = _characterize("force-per-amp")
    assert r.returncode == 0, r.stderr
    # N * K_t / r for the profile's torque constant, within 2 %
    ideal = 6 * 0.078 / 0.04825
    assert out["ideal_n_kt_over_r"] == pytest.approx(ideal, rel=1e-3)
    assert out["force_per_amp_n_per_a"] == pytest.approx(ideal, rel=0.02)


def test_plant_characterize_belt_mode_and_friction_match_the_model() -> None:
    r, out = _characterize("belt-mode", "friction")
    assert r.returncode == 0, r.stderr
    assert "backdrive_force_n" not in out
    # the belt mode: probe mass on belt compliance
    assert out["belt_mode_hz"] == pytest.approx(out["belt_mode_model_hz"], rel=0.10)
    # the friction sweep, from current and encoder only: the plant's sliding friction
    # (gearbox + rail Coulomb) and the paper's motor damping b_m (N/r)^2
    p = PlantParams()
    assert out["friction_coulomb_n"] == pytest.approx(
        p.gearbox_coulomb_n + p.rail_coulomb_n, rel=0.05)
    assert out["friction_damping_n_s_per_m"] == pytest.approx(
        out["friction_damping_nominal_n_s_per_m"], rel=0.03)
    assert out["gear_coulomb_n"] == pytest.approx(out["friction_coulomb_n"] - 0.3)


def test_plant_characterize_keeps_what_it_measured_when_a_step_fails() -> None:
    # a probe too stiff to slide: the friction sweep refuses; the belt mode before it stays
    r, out = _characterize("belt-mode", "friction",
                           sets=("--set", "sim.plant.gearbox_coulomb_n=40.0"))
    assert r.returncode != 0, r.stderr
    assert "friction sweep: failed: friction sweep: the probe slid steadily in 0" in r.stderr
    assert "belt_mode_hz" in out and "friction_coulomb_n" not in out
