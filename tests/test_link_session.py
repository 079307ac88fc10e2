"""The link's key space, LinkConfig, the zenoh config it builds, and real loopback sessions."""

from __future__ import annotations

import json
import queue
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh

from qdd_appliance.errors import ConfigError, LinkError
from qdd_appliance.link import keys
from qdd_appliance.link.session import (
    FIRST_CONNECT_MS,
    HIGH_LATENCY,
    LinkConfig,
    LinkSessionError,
    _connects_first,
    _first_connect,
    open_session,
    zenoh_config,
)

from .delayproxy import free_port
from .waiting import WAIT_S, wait_matching
from .zenohpair import connected_sessions

# -- keys ---------------------------------------------------------------------

def test_device_keys_follow_the_documented_space() -> None:
    k = keys.device_keys("bench-01")
    assert k.telemetry("HEARTBEAT") == "qdd/bench-01/telemetry/HEARTBEAT"
    assert k.telemetry("QDD_PROBE_STATE") == "qdd/bench-01/telemetry/QDD_PROBE_STATE"
    assert (k.events, k.cmd, k.ack, k.presence) == (
        "qdd/bench-01/events", "qdd/bench-01/cmd", "qdd/bench-01/ack", "qdd/bench-01/presence")
    assert keys.operator_presence("alice") == "qdd/operator/alice/presence"
    for key in (k.telemetry("HEARTBEAT"), k.events, k.cmd, k.ack, k.presence,
                keys.operator_presence("alice"), keys.telemetry_monitor(), k.telemetry_all):
        assert str(zenoh.KeyExpr(key)) == key  # valid and canonical


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a b", "dev$", "é", "operator"])
def test_bad_device_names_name_link_device(bad: str) -> None:
    with pytest.raises(ConfigError) as e:
        keys.device_keys(bad)
    assert e.value.key == "link.device"
    assert "link.device" in str(e.value)
    with pytest.raises(ConfigError, match=r"link\.device"):
        LinkConfig(device=bad)


def test_bad_message_and_operator_names_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"link\.message"):
        keys.device_keys("d").telemetry("A/B")
    with pytest.raises(ConfigError, match=r"link\.operator"):
        keys.operator_presence("")


def test_wildcards_match_what_monitors_need() -> None:
    monitor = zenoh.KeyExpr(keys.telemetry_monitor())
    assert str(monitor) == "qdd/*/telemetry/**"
    a, b = keys.device_keys("a"), keys.device_keys("b")
    assert monitor.includes(a.telemetry("HEARTBEAT"))
    assert monitor.includes(b.telemetry("QDD_PROBE_STATE"))
    for other in (a.events, a.cmd, a.ack, a.presence, keys.operator_presence("x")):
        assert not monitor.intersects(other)
    one = zenoh.KeyExpr(keys.telemetry_monitor("a"))
    assert one.includes(a.telemetry("HEARTBEAT")) and not one.includes(b.telemetry("HEARTBEAT"))
    assert zenoh.KeyExpr(a.telemetry_all).includes(a.telemetry("HEARTBEAT"))
    ops = zenoh.KeyExpr(keys.operators_presence())
    assert ops.includes(keys.operator_presence("x")) and not ops.intersects(a.presence)


def test_key_kind_parses_our_keys_only() -> None:
    k = keys.device_keys("d")
    assert keys.key_kind(k.telemetry("HEARTBEAT")) == "telemetry"
    assert [keys.key_kind(x) for x in (k.events, k.cmd, k.ack, k.presence)] == [
        "events", "cmd", "ack", "presence"]
    for other in ("qdd/d", "other/d/events", "qdd/operator/x/presence", "qdd/d/telemetry",
                  "qdd/d/telemetry/A/B", "qdd/d/nope"):
        assert keys.key_kind(other) is None


# -- LinkConfig and the zenoh config ------------------------------------------

def _get(cfg: zenoh.Config, key: str) -> object:
    return json.loads(cfg.get_json(key))


@pytest.mark.parametrize("profile", ["normal", "high-latency"])
def test_multicast_scouting_is_off_and_only_given_endpoints_listen(profile: str) -> None:
    ep = "tcp/127.0.0.1:7447"
    for cfg in (LinkConfig(profile=profile, listen=(ep,)),  # type: ignore[arg-type]
                LinkConfig(profile=profile, mode="client", connect=(ep,))):  # type: ignore[arg-type]
        z = zenoh_config(cfg)
        assert _get(z, "scouting/multicast/enabled") is False
        assert _get(z, "mode") == cfg.mode
        assert _get(z, "listen/endpoints") == list(cfg.listen)
        assert _get(z, "connect/endpoints") == list(cfg.connect)


def test_high_latency_profile_values_are_in_the_config() -> None:
    normal = zenoh_config(LinkConfig())
    high = zenoh_config(LinkConfig(profile="high-latency"))
    for key in ("transport/unicast/open_timeout", "transport/unicast/accept_timeout"):
        assert _get(normal, key) == 10000
        assert _get(high, key) == HIGH_LATENCY[key] >= 60000
    assert _get(normal, "transport/link/tx/lease") == 10000
    assert _get(high, "transport/link/tx/lease") == 60000
    assert _get(high, "queries_default_timeout") == 60000
    assert _get(high, "routing/interests/timeout") == 60000
    text = str(high)
    assert '"open_timeout":60000' in text.replace(" ", "")


def test_security_settings_reach_the_config() -> None:
    cfg = LinkConfig(listen=("tls/127.0.0.1:7447",), tls_root_ca="/ca.pem",
                     tls_cert="/c.pem", tls_key="/k.pem", tls_mtls=True,
                     user="op", password="secret", timestamping=False)
    z = zenoh_config(cfg)
    tls = "transport/link/tls"
    assert _get(z, f"{tls}/root_ca_certificate") == "/ca.pem"
    assert _get(z, f"{tls}/listen_certificate") == "/c.pem"
    assert _get(z, f"{tls}/connect_private_key") == "/k.pem"
    assert _get(z, f"{tls}/enable_mtls") is True
    assert _get(z, "transport/auth/usrpwd/user") == "op"
    assert _get(z, "timestamping/enabled") is False


@pytest.mark.parametrize(("kwargs", "key"), [
    ({"mode": "router"}, "link.mode"),
    ({"profile": "satellite"}, "link.profile"),
    ({"listen": ("127.0.0.1:7447",)}, "link.listen"),
    ({"mode": "client"}, "link.connect"),
    ({"tls_cert": "/c.pem"}, "link.tls_key"),
    ({"tls_mtls": True}, "link.tls_mtls"),
    ({"listen": ("tls/127.0.0.1:7447",)}, "link.tls_cert"),
    ({"user": "op"}, "link.password"),
])
def test_link_config_errors_name_the_key(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as e:
        LinkConfig(**kwargs)  # type: ignore[arg-type]
    assert e.value.key == key


def test_open_errors_become_link_session_errors() -> None:
    port = free_port()
    with open_session(LinkConfig(listen=(f"tcp/127.0.0.1:{port}",))):
        with pytest.raises(LinkSessionError, match="Address already in use") as e:
            open_session(LinkConfig(listen=(f"tcp/127.0.0.1:{port}",)))
        assert isinstance(e.value, LinkError) and e.value.code == "link"
    with pytest.raises(LinkSessionError, match="client"):
        open_session(LinkConfig(mode="client", connect=(f"tcp/127.0.0.1:{free_port()}",)))


def test_a_connecting_peer_is_connected_when_open_returns() -> None:
    """open_session's first try: connected once it returns (no put lost to a connection
    still forming); an endpoint that does not answer still opens, retrying behind."""
    port = free_port()
    with open_session(LinkConfig(listen=(f"tcp/127.0.0.1:{port}",))) as listener:
        got: queue.Queue[zenoh.Sample] = queue.Queue()
        sub = listener.declare_subscriber("qdd/t/first", got.put)
        for _ in range(3):
            with open_session(LinkConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",))) as s:
                s.put("qdd/t/first", b"1")  # at once: no wait for matching
                assert got.get(timeout=WAIT_S).payload.to_bytes() == b"1"
        sub.undeclare()
    with open_session(LinkConfig(listen=(), connect=(f"tcp/127.0.0.1:{free_port()}",))):
        pass  # nobody there: opens all the same (zenoh keeps trying to connect)
    connecting = LinkConfig(listen=(), connect=("tcp/127.0.0.1:7447",))
    assert _connects_first(connecting)
    first = _first_connect(zenoh_config(connecting))
    assert json.loads(first.get_json("connect/exit_on_failure")) is True
    assert json.loads(first.get_json("connect/timeout_ms")) == FIRST_CONNECT_MS
    for plain in (LinkConfig(), LinkConfig(connect=("tcp/127.0.0.1:7447",), profile="high-latency"),
                  LinkConfig(mode="client", connect=("tcp/127.0.0.1:7447",))):
        assert not _connects_first(plain)  # a listener, the slow profile, a client


# -- two real sessions on loopback ---------------------------------------------

@dataclass
class Pair:
    listener: zenoh.Session
    connector: zenoh.Session


@pytest.fixture
def pair() -> Iterator[Pair]:
    with connected_sessions() as (a, b):
        yield Pair(a, b)


def test_two_sessions_exchange_a_mavlink_payload(pair: Pair) -> None:
    key = keys.device_keys("bench").telemetry("HEARTBEAT")
    got: queue.Queue[zenoh.Sample] = queue.Queue()
    sub = pair.connector.declare_subscriber(keys.telemetry_monitor(), got.put)
    pub = pair.listener.declare_publisher(key, encoding=zenoh.Encoding(keys.MAVLINK_ENCODING))
    wait_matching(pub)
    frame = bytes([0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0]) + bytes(11)
    pub.put(frame)
    sample = got.get(timeout=WAIT_S)
    assert str(sample.key_expr) == key
    assert sample.payload.to_bytes() == frame
    assert str(sample.encoding) == keys.MAVLINK_ENCODING
    assert sample.timestamp is not None  # timestamping is on by default
    pub.undeclare()
    sub.undeclare()


def test_presence_token_is_seen_to_appear_and_disappear(pair: Pair) -> None:
    presence = keys.device_keys("bench").presence
    token = pair.listener.liveliness().declare_token(presence)
    seen: queue.Queue[zenoh.Sample] = queue.Queue()
    # declared after the token: history=True reports the token already there
    sub = pair.connector.liveliness().declare_subscriber("qdd/*/presence", seen.put,
                                                         history=True)
    put = seen.get(timeout=WAIT_S)
    assert (str(put.key_expr), put.kind) == (presence, zenoh.SampleKind.PUT)
    token.undeclare()
    gone = seen.get(timeout=WAIT_S)
    assert (str(gone.key_expr), gone.kind) == (presence, zenoh.SampleKind.DELETE)
    op = pair.connector.liveliness().declare_token(keys.operator_presence("alice"))
    ops: queue.Queue[zenoh.Sample] = queue.Queue()
    op_sub = pair.listener.liveliness().declare_subscriber(keys.operators_presence(), ops.put,
                                                           history=True)
    assert ops.get(timeout=WAIT_S).kind == zenoh.SampleKind.PUT
    op.undeclare()
    assert ops.get(timeout=WAIT_S).kind == zenoh.SampleKind.DELETE
    op_sub.undeclare()
    sub.undeclare()
