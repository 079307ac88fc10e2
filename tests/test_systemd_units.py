"""The systemd units in systemd/: verified by systemd itself, then their key settings.

``systemd-analyze verify`` runs under a temporary ``--root`` that holds a copy of the
host's system units (sysinit.target and the rest) and a stand-in executable at every
path an ``Exec*=`` line names, so the real unit text is verified unchanged. Any
line it prints, warnings included, fails the test.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

UNITS = Path(__file__).resolve().parents[1] / "systemd"
SERVICES = sorted(UNITS.glob("*.service"))
ANALYZE = shutil.which("systemd-analyze")
HOST_UNITS = next((p for p in (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system"))
                   if (p / "sysinit.target").exists()), None)
NETWORKD = next((p for p in (Path("/usr/lib/systemd/systemd-networkd"),
                             Path("/lib/systemd/systemd-networkd")) if p.exists()), None)
EXEC_PREFIXES = "-@:+!"

needs_analyze = pytest.mark.skipif(ANALYZE is None or HOST_UNITS is None,
                                   reason="systemd-analyze (package systemd) is not installed")

Unit = dict[str, list[tuple[str, str]]]


def parse_unit(path: Path) -> Unit:
    """Sections -> (key, value) in file order; repeated keys kept, comments dropped."""
    out: Unit = {}
    section = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            out.setdefault(section, [])
            continue
        key, sep, value = line.partition("=")
        assert sep, f"{path.name}: not a key=value line: {raw!r}"
        out[section].append((key.strip(), value.strip()))
    return out


def values(unit: Unit, section: str, key: str) -> list[str]:
    return [v for k, v in unit.get(section, []) if k == key]


def one(unit: Unit, section: str, key: str) -> str:
    got = values(unit, section, key)
    assert len(got) == 1, f"[{section}] {key}= set {len(got)} times, expected once"
    return got[0]


def exec_argv(value: str) -> list[str]:
    return shlex.split(value.lstrip(EXEC_PREFIXES))


def exec_paths(unit: Unit) -> set[str]:
    return {exec_argv(v)[0] for k, v in unit.get("Service", []) if k.startswith("Exec")}


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    assert HOST_UNITS is not None
    root = tmp_path_factory.mktemp("root")
    shutil.copytree(HOST_UNITS, root / "usr/lib/systemd/system", symlinks=True)
    system = root / "etc/systemd/system"
    system.mkdir(parents=True)
    for service in SERVICES:
        shutil.copy2(service, system / service.name)
        for exe in exec_paths(parse_unit(service)):
            stand_in = root / exe.lstrip("/")
            stand_in.parent.mkdir(parents=True, exist_ok=True)
            stand_in.write_text("#!/bin/sh\nexit 0\n")
            stand_in.chmod(0o755)
    return root


def verify(root: Path, unit: Path) -> subprocess.CompletedProcess[str]:
    assert ANALYZE is not None
    return subprocess.run([ANALYZE, "verify", f"--root={root}", str(unit)],
                          capture_output=True, text=True, timeout=60, check=False)


def test_there_are_units_to_verify() -> None:
    assert {p.name for p in SERVICES} >= {"qdd-appliance.service", "qdd-can0.service"}


@needs_analyze
@pytest.mark.parametrize("service", SERVICES, ids=lambda p: p.name)
def test_systemd_analyze_verify_prints_nothing(root: Path, service: Path) -> None:
    result = verify(root, root / "etc/systemd/system" / service.name)
    printed = (result.stdout + result.stderr).strip()
    assert printed == "", f"systemd-analyze verify {service.name}:\n{printed}"
    assert result.returncode == 0


@needs_analyze
def test_verify_harness_reports_a_broken_unit(root: Path) -> None:
    """The harness is not vacuous: an unknown key and a missing binary are reported."""
    text = (UNITS / "qdd-appliance.service").read_text()
    text = text.replace("WatchdogSec=2", "WatchdogSec=2\nWatchDogSecs=2")
    text = text.replace("/opt/qdd-appliance/.venv/bin/qdd run", "/opt/nowhere/qdd run")
    broken = root / "etc/systemd/system/qdd-broken.service"
    broken.write_text(text)
    try:
        result = verify(root, broken)
    finally:
        broken.unlink()
    printed = result.stdout + result.stderr
    assert "Unknown key 'WatchDogSecs'" in printed
    assert "/opt/nowhere/qdd" in printed


@needs_analyze
def test_appliance_exposure_is_ok(root: Path) -> None:
    """``systemd-analyze security`` rates the hardening at most 3.0 ("OK")."""
    assert ANALYZE is not None
    result = subprocess.run(
        [ANALYZE, "security", "--offline=yes", "--threshold=30", f"--root={root}",
         str(root / "etc/systemd/system/qdd-appliance.service")],
        capture_output=True, text=True, timeout=60, check=False)
    overall = re.search(r"Overall exposure level.*", result.stdout)
    assert result.returncode == 0, overall.group(0) if overall else result.stdout + result.stderr


def test_appliance_is_notify_with_watchdog_and_safe_stop() -> None:
    unit = parse_unit(UNITS / "qdd-appliance.service")
    assert one(unit, "Service", "Type") == "notify"
    assert one(unit, "Service", "NotifyAccess") == "main"
    assert one(unit, "Service", "WatchdogSec") == "2"
    assert one(unit, "Service", "Restart") == "on-failure"
    assert one(unit, "Service", "RestartSec") == "2"
    config = ["--config", "/etc/qdd-appliance/pi.toml"]
    assert exec_argv(one(unit, "Service", "ExecStart")) == [
        "/opt/qdd-appliance/.venv/bin/qdd", "run", *config]
    assert exec_argv(one(unit, "Service", "ExecStopPost")) == [
        "/opt/qdd-appliance/.venv/bin/qdd", "safe-stop", *config]


def test_appliance_runs_real_time_as_qdd_after_can0() -> None:
    unit = parse_unit(UNITS / "qdd-appliance.service")
    expected = {"CPUSchedulingPolicy": "fifo", "CPUSchedulingPriority": "50",
                "CPUAffinity": "3", "LimitRTPRIO": "50", "LimitMEMLOCK": "infinity",
                "User": "qdd"}
    assert {k: one(unit, "Service", k) for k in expected} == expected
    assert "dialout" in one(unit, "Service", "SupplementaryGroups").split()
    assert "qdd-can0.service" in one(unit, "Unit", "Requires").split()
    assert "qdd-can0.service" in one(unit, "Unit", "After").split()
    families = one(unit, "Service", "RestrictAddressFamilies").split()
    assert {"AF_CAN", "AF_UNIX"} <= set(families)
    for breaks_it in ("PrivateNetwork", "PrivateDevices", "RestrictRealtime"):
        assert values(unit, "Service", breaks_it) in ([], ["no"]), breaks_it


def test_can0_oneshot_runs_the_three_ip_commands_in_order() -> None:
    unit = parse_unit(UNITS / "qdd-can0.service")
    assert one(unit, "Service", "Type") == "oneshot"
    assert one(unit, "Service", "RemainAfterExit") == "yes"
    commands = [exec_argv(v) for v in values(unit, "Service", "ExecStart")]
    ip = commands[0][0]
    assert ip in ("/sbin/ip", "/usr/sbin/ip", "/bin/ip", "/usr/bin/ip")
    assert [" ".join(c) for c in commands] == [
        f"{ip} link set can0 down",
        f"{ip} link set can0 up type can bitrate 1000000 restart-ms 100 berr-reporting on",
        f"{ip} link set can0 txqueuelen 1000",
    ]


@pytest.mark.skipif(not Path("/etc/debian_version").exists(), reason="not a Debian host")
def test_ip_path_exists_on_debian() -> None:
    unit = parse_unit(UNITS / "qdd-can0.service")
    assert all(Path(p).exists() for p in exec_paths(unit)), exec_paths(unit)


def test_networkd_file_sets_the_same_bus() -> None:
    net = parse_unit(UNITS / "80-can0.network")
    assert one(net, "Match", "Name") == "can0"
    assert one(net, "CAN", "BitRate") == "1M"
    assert one(net, "CAN", "RestartSec") == "100ms"
    assert one(net, "CAN", "BusErrorReporting") == "yes"
    assert one(net, "Link", "RequiredForOnline") == "no"


@pytest.mark.skipif(NETWORKD is None, reason="systemd-networkd is not installed")
def test_networkd_keys_are_known_to_this_networkd() -> None:
    """networkd's key table (gperf) holds 'Section.Key' strings: each key must be there."""
    assert NETWORKD is not None
    table = NETWORKD.read_bytes()
    assert b"CAN.BitRate\0" in table and b"CAN.BitRates\0" not in table  # the probe works
    net = parse_unit(UNITS / "80-can0.network")
    unknown = [f"{s}.{k}" for s, pairs in net.items() for k, _ in pairs
               if f"{s}.{k}".encode() + b"\0" not in table]
    assert unknown == []
