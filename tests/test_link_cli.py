"""``qdd monitor``, ``qdd cmd``, ``qdd param`` against fake appliances on loopback zenoh."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import click
import pytest
from click.testing import CliRunner, Result

from qdd_appliance.cli import linkopts as lo
from qdd_appliance.cli.link import link_cli, register
from qdd_appliance.config.link import LinkConfig

from .delayproxy import free_port
from .linkfake import FakeAppliance, Loopback, fake_appliance, loopback


@pytest.fixture(scope="module")
def lb() -> Iterator[Loopback]:
    with loopback() as lb:
        yield lb


@pytest.fixture(scope="module")
def ward(lb: Loopback) -> Iterator[tuple[FakeAppliance, FakeAppliance]]:
    with fake_appliance(lb, "bed-1", rate_hz=10.0) as a, \
            fake_appliance(lb, "bed-2", rate_hz=10.0) as b:
        b.state = 3  # IN_CONTACT
        yield a, b


def run(lb: Loopback, *args: str) -> Result:
    """The command, connected to the loopback session."""
    return CliRunner().invoke(link_cli, [*args, "--connect", lb.endpoint],
                              catch_exceptions=False)


def test_register_adds_the_link_commands() -> None:
    group = click.Group("qdd")
    register(group)
    assert sorted(group.commands) == ["bridge", "cmd", "fleet", "monitor", "param"]
    help_text = CliRunner().invoke(link_cli, ["cmd", "--help"]).output
    assert "6 no answer" in help_text and "--expiry" in help_text


def test_monitor_once_prints_one_snapshot_per_device(lb: Loopback, ward: object) -> None:
    res = run(lb, "monitor", "--once", "--json", "--device", "bed-1", "--device", "bed-2")
    assert res.exit_code == lo.EXIT_OK, res.output
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    assert [r["device"] for r in rows] == ["bed-1", "bed-2"]
    assert [r["state"] for r in rows] == ["STANDBY", "IN_CONTACT"]
    assert rows[1]["armed"] is True and rows[1]["force_n"] == pytest.approx(4.9)
    assert rows[0]["setpoint_n"] == 5.0 and rows[0]["temperature_c"] == 25.0
    assert rows[0]["position_mm"] == pytest.approx(41.9) and rows[0]["faults"] == []


def test_monitor_once_without_devices_shows_all(lb: Loopback, ward: object) -> None:
    res = run(lb, "monitor", "--once")
    assert res.exit_code == lo.EXIT_OK, res.output
    lines = res.stdout.splitlines()
    assert [ln.split()[0] for ln in lines] == ["bed-1", "bed-2"]
    assert "IN_CONTACT" in lines[1] and "F=  4.90 N" in lines[1]


def test_monitor_once_for_an_absent_device_exits_6(lb: Loopback, ward: object) -> None:
    res = run(lb, "monitor", "--once", "--device", "bed-9", "--wait", "0.5")
    assert res.exit_code == lo.EXIT_NO_ANSWER
    assert "no telemetry from bed-9" in res.stderr


def test_live_monitor_is_an_operator_station(lb: Loopback) -> None:
    with fake_appliance(lb, "bed-live", rate_hz=10.0) as app:
        res = run(lb, "monitor", "--device", "bed-live", "--duration", "1.6",
                  "--name", "station")
        assert res.exit_code == lo.EXIT_OK, res.output
        lines = res.stdout.splitlines()
        assert lines and all(ln.startswith("bed-live") for ln in lines)
        gcs = [h for h in app.seen.heartbeats if h.type == 6]  # MAV_TYPE_GCS
        assert gcs and gcs[0].get_srcSystem() == 255
    res = run(lb, "monitor", "--device", "bed-gone", "--duration", "0.3", "--json")
    assert res.exit_code == lo.EXIT_OK and res.stdout == ""  # nothing seen, nothing shown


def test_link_options_reach_the_link_config() -> None:
    opts = lo.LinkOptions(("tcp/127.0.0.1:1",), "client", "high-latency", None, None)
    cfg = opts.link_config()
    assert (cfg.mode, cfg.profile, cfg.connect) == ("client", "high-latency",
                                                    ("tcp/127.0.0.1:1",))
    assert lo.LinkOptions((), "peer", "normal", None, None).link_config().connect == (
        "tcp/127.0.0.1:7447",)


def test_cmd_accepted_exits_0(lb: Loopback, ward: tuple[FakeAppliance, FakeAppliance]) -> None:
    res = run(lb, "cmd", "bed-1", "set-force", "6.5", "--timeout", "2")
    assert res.exit_code == lo.EXIT_OK, res.output
    assert "set-force #" in res.stdout and "on bed-1: ACCEPTED" in res.stdout
    assert ward[0].seen.executed[-1][2] == 6.5


def test_cmd_refused_exits_4_with_the_reason(lb: Loopback, ward: object) -> None:
    res = run(lb, "cmd", "bed-1", "set-force", "50", "--timeout", "2", "--json")
    assert res.exit_code == lo.EXIT_REFUSED
    assert "DENIED (RANGE)" in res.stderr and "above 20 N" in res.stderr
    out = json.loads(res.stdout)
    assert out["outcome"] == "DENIED" and out["attempts"] == 1


def test_cmd_unanswered_exits_6(lb: Loopback) -> None:
    with fake_appliance(lb, "mute") as app:
        app.mute = True
        res = run(lb, "cmd", "mute", "arm", "--retries", "1", "--timeout", "0.1")
    assert res.exit_code == lo.EXIT_NO_ANSWER
    assert "NO_ACK" in res.stderr and "after 2 attempts" in res.stderr


@pytest.mark.parametrize("args", [
    ("cmd", "bed-1", "set-force"),  # no force
    ("cmd", "bed-1", "set-force", "lots"),
    ("cmd", "bed/1", "arm"),  # not a device name
    ("cmd", "bed-1", "arm", "--connect", "nonsense"),
    ("param", "bed-1", "set", "CTL_KP"),  # no value
    ("param", "bed-1", "list", "CTL_KP"),
])
def test_usage_errors_exit_2(lb: Loopback, args: tuple[str, ...]) -> None:
    res = run(lb, *args)
    assert res.exit_code == lo.EXIT_USAGE, res.output
    assert res.stderr.startswith("error: ")


def test_a_bad_signing_key_exits_2(lb: Loopback, tmp_path: Path) -> None:
    key = tmp_path / "short.key"
    key.write_bytes(b"123")
    res = run(lb, "cmd", "bed-1", "arm", "--signing-key", str(key))
    assert res.exit_code == lo.EXIT_USAGE and "32 bytes or 64 hex" in res.stderr


def test_no_session_exits_3() -> None:
    res = CliRunner().invoke(link_cli, ["cmd", "bed-1", "arm", "--mode", "client",
                                        "--connect", f"tcp/127.0.0.1:{free_port()}"])
    assert res.exit_code == lo.EXIT_LINK and "cannot open the zenoh session" in res.stderr


def test_param_list_get_set(lb: Loopback, ward: tuple[FakeAppliance, FakeAppliance]) -> None:
    res = run(lb, "param", "bed-2", "list")
    assert res.exit_code == lo.EXIT_OK, res.output
    assert [ln.split()[0] for ln in res.stdout.splitlines()] == [
        "CTL_FORCE", "CTL_KP", "CTL_KI", "SAF_FORCE_LIM"]
    res = run(lb, "param", "bed-2", "list", "--json")
    assert json.loads(res.stdout)["CTL_KI"] == 1.0
    res = run(lb, "param", "bed-2", "get", "CTL_FORCE")
    assert (res.exit_code, res.stdout.strip()) == (lo.EXIT_OK, "CTL_FORCE 5")
    res = run(lb, "param", "bed-2", "set", "CTL_KI", "2.5")
    assert (res.exit_code, res.stdout.strip()) == (lo.EXIT_OK, "CTL_KI 2.5")
    assert ward[1].params["CTL_KI"].value == 2.5


def test_param_refused_or_unknown_exits_4(lb: Loopback, ward: object) -> None:
    res = run(lb, "param", "bed-2", "set", "SAF_FORCE_LIM", "50")
    assert res.exit_code == lo.EXIT_REFUSED
    assert "SAF_FORCE_LIM = 50 refused, still 12" in res.stderr and "[1, 20]" in res.stderr
    res = run(lb, "param", "bed-2", "get", "NOPE", "--timeout", "0.2", "--retries", "1")
    assert res.exit_code == lo.EXIT_REFUSED and "unknown parameter 'NOPE'" in res.stderr


def test_exit_codes_are_distinct() -> None:
    codes = [lo.EXIT_OK, lo.EXIT_USAGE, lo.EXIT_LINK, lo.EXIT_REFUSED, lo.EXIT_FAILED,
             lo.EXIT_NO_ANSWER]
    assert len(set(codes)) == len(codes)


def test_tls_and_login_options_reach_the_link_config(tmp_path: Path) -> None:
    secret = tmp_path / "pw"
    secret.write_text("s3cret\n")
    kw = {"mode": "client", "profile": "normal", "connect": ("tls/127.0.0.1:7447",),
          "signing_key": None, "operator_name": None, "system_id": 1,
          "tls_root_ca": "ca.pem", "tls_cert": "op.pem", "tls_key": "op.key",
          "tls_no_verify_name": True, "user": "nurse", "password_file": str(secret)}
    cfg = lo.options(kw).link_config()
    assert (cfg.tls_root_ca, cfg.tls_cert, cfg.tls_key) == ("ca.pem", "op.pem", "op.key")
    assert cfg.tls_mtls and not cfg.tls_verify_name
    assert (cfg.user, cfg.password) == ("nurse", "s3cret")


def test_monitor_reaches_a_tls_appliance_with_its_ca(tmp_path: Path) -> None:
    """The far-end tools reach the secure config: a TLS listener (the appliance's side,
    as configs/link-secure.toml has it) answers a monitor given the CA; without it, or
    with another CA, the monitor never gets through."""
    from qdd_appliance.link.session import open_session

    from .certs import OPENSSL, make_ca, make_leaf

    if OPENSSL is None:
        pytest.skip("the openssl CLI is not installed")
    ca, other = make_ca(tmp_path, "qdd-ca"), make_ca(tmp_path, "other-ca")
    leaf = make_leaf(tmp_path, ca, "appliance")
    ep = f"tls/127.0.0.1:{free_port()}"
    listener = LinkConfig(listen=(ep,), tls_cert=leaf.cert, tls_key=leaf.key)
    with open_session(listener) as s:
        lb = Loopback(ep, s)
        with fake_appliance(lb, "secure-1", rate_hz=10.0):
            ok = CliRunner().invoke(link_cli, ["monitor", "--once", "--json", "--device",
                                               "secure-1", "--connect", ep, "--mode",
                                               "client", "--tls-root-ca", ca.cert],
                                    catch_exceptions=False)
            assert ok.exit_code == lo.EXIT_OK, ok.output
            assert json.loads(ok.stdout.splitlines()[0])["device"] == "secure-1"
            wrong = CliRunner().invoke(link_cli, ["monitor", "--once", "--device",
                                                  "secure-1", "--connect", ep, "--mode",
                                                  "client", "--tls-root-ca", other.cert],
                                       catch_exceptions=False)
            assert wrong.exit_code in (lo.EXIT_LINK, lo.EXIT_NO_ANSWER), wrong.output
