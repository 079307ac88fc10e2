"""The link on by default and safe by default (issue 16): with no endpoint the appliance
listens on loopback, where every far-end tool dials; beyond loopback only with TLS and
MAVLink signing, or an explicit insecure = true."""

from __future__ import annotations

from pathlib import Path

import pytest

from qdd_appliance.config.app import AppConfig, ConfigProblems, load_config
from qdd_appliance.config.link import DEFAULT_LISTEN, is_local

from .clirun import qdd

SIM = "configs/sim.toml"
KEY = "00" * 32


def _cfg(*sets: str) -> AppConfig:
    return load_config(SIM, env={}, overrides=["link.enabled=true", *sets])


def test_no_endpoint_listens_on_loopback_where_the_tools_dial() -> None:
    assert _cfg().link.session.listen == DEFAULT_LISTEN == ("tcp/127.0.0.1:7447",)
    assert load_config(SIM, env={}).link.session.listen == DEFAULT_LISTEN  # sim.toml: on
    off = load_config(SIM, env={}, overrides=["link.enabled=false"])
    assert off.link.session.listen == ()  # off: nothing listens


@pytest.mark.parametrize("endpoint, local", [
    ("tcp/127.0.0.1:7447", True), ("tcp/127.8.0.1:7000", True), ("tcp/[::1]:7447", True),
    ("tcp/localhost:7447", True), ("unixsock-stream//run/qdd.sock", True),
    ("tcp/0.0.0.0:7447", False), ("tcp/[::]:7447", False), ("tls/192.168.1.20:7447", False),
    ("tcp/qdd-01.local:7447", False), ("tcp/127.0.0.1:7447#iface=lo", True)])
def test_what_counts_as_this_host_only(endpoint: str, local: bool) -> None:
    assert is_local(endpoint) is local


def test_a_plain_listen_beyond_loopback_is_refused_naming_the_keys() -> None:
    with pytest.raises(ConfigProblems) as err:
        _cfg("link.listen=tcp/0.0.0.0:7447")
    text = str(err.value)
    assert "link.listen" in text and "without TLS" in text
    assert "link.signing_key" in text and "arm the motor" in text


def test_tls_without_signing_is_refused_and_with_it_accepted(tmp_path: Path) -> None:
    tls = ["link.listen=tls/0.0.0.0:7447", "link.tls_cert=/etc/qdd/a.pem",
           "link.tls_key=/etc/qdd/a.key"]
    with pytest.raises(ConfigProblems, match=r"link\.signing_key"):
        _cfg(*tls)
    cfg = _cfg(*tls, f"link.signing_key={KEY}")
    assert cfg.link.session.listen == ("tls/0.0.0.0:7447",)


def test_insecure_is_explicit() -> None:
    cfg = _cfg("link.listen=tcp/0.0.0.0:7447", "link.insecure=true")
    assert cfg.link.session.insecure


def test_config_check_refuses_the_combination() -> None:
    ran = qdd("config", "check", SIM, "--set", "link.enabled=true",
              "--set", "link.listen=tcp/0.0.0.0:7447", env={})
    assert ran.returncode != 0
    out = ran.stdout + ran.stderr
    assert "link.listen" in out and "link.signing_key" in out


def test_the_device_config_enables_the_link_on_loopback() -> None:
    cfg = load_config("configs/pi.toml", env={})
    assert cfg.link.enabled and cfg.link.session.listen == DEFAULT_LISTEN
