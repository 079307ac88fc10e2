"""The link's security on loopback: TLS, mTLS, user/password and the shipped ACL example.

Real zenoh sessions on 127.0.0.1, multicast scouting off, free ports. A refused
connector is opened in client mode, where zenoh fails at open instead of retrying in
the background, so refusals are immediate. Certificates come from ``tests/certs.py``
(the openssl CLI); those tests skip without it.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import fields, replace
from pathlib import Path

import pytest
import zenoh

from qdd_appliance.config.app import load_config
from qdd_appliance.errors import ConfigError
from qdd_appliance.link import keys
from qdd_appliance.link.session import (
    LinkConfig,
    LinkSessionError,
    check_dictionary,
    close_session,
    matching,
    open_session,
    zenoh_config,
)
from qdd_appliance.link.station.operator import Operator

from .certs import OPENSSL, Pem, make_ca, make_leaf
from .delayproxy import free_port
from .linkfake import FakeAppliance
from .waiting import WAIT_S, never, wait_for, wait_matching

REPO = Path(__file__).resolve().parent.parent
ACL_EXAMPLE = REPO / "configs" / "link-acl.json5"
SECURE_SNIPPET = REPO / "configs" / "link-secure.toml"
QUIET_S = 0.5  # how long something denied must stay away, after what was allowed came
USERS = {"alice": "wonderland", "bob": "builder", "mallory": "evil"}  # mallory: not in the ACL
DEVICE = "bench"
K = keys.device_keys(DEVICE)

needs_openssl = pytest.mark.skipif(OPENSSL is None, reason="the openssl CLI is not installed")


class Pki:
    """A CA with an appliance and operator certificates, and a second, foreign CA."""

    def __init__(self, directory: Path) -> None:
        self.ca = make_ca(directory, "test-ca")
        self.appliance = make_leaf(directory, self.ca, "appliance")
        self.alice = make_leaf(directory, self.ca, "operator-alice")  # in the ACL example
        self.eve = make_leaf(directory, self.ca, "operator-eve")  # same CA, not in the ACL
        self.elsewhere = make_leaf(directory, self.ca, "elsewhere",
                                   san="DNS:elsewhere.example")
        self.other_ca = make_ca(directory, "other-ca")
        self.mallory = make_leaf(directory, self.other_ca, "operator-mallory")


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    if OPENSSL is None:
        pytest.skip("the openssl CLI is not installed")
    return Pki(tmp_path_factory.mktemp("pki"))


@pytest.fixture(scope="module")
def users_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("auth") / "link-users"
    path.write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    return str(path)


# -- helpers -------------------------------------------------------------------------

def tls_listener(pki: Pki, cert: Pem | None = None, **kw: object) -> LinkConfig:
    cert = cert or pki.appliance
    return LinkConfig(listen=(f"tls/127.0.0.1:{free_port()}",), tls_root_ca=pki.ca.cert,
                      tls_cert=cert.cert, tls_key=cert.key, **kw)  # type: ignore[arg-type]


def connector(listener: LinkConfig, *, host: str = "127.0.0.1", **kw: object) -> LinkConfig:
    """A peer that dials the listener's endpoint (optionally by another host name)."""
    proto, _, addr = listener.listen[0].partition("/")
    port = addr.rpartition(":")[2]
    return LinkConfig(connect=(f"{proto}/{host}:{port}",), **kw)  # type: ignore[arg-type]


def wait_peers(*sessions: zenoh.Session) -> None:
    wait_for(lambda: all(s.info.peers_zid() for s in sessions), WAIT_S,
             "the sessions to connect")


def exchange(sender: zenoh.Session, receiver: zenoh.Session) -> bytes:
    """Publish one sample on a telemetry key and return what the receiver got."""
    got: queue.Queue[zenoh.Sample] = queue.Queue()
    sub = receiver.declare_subscriber(K.telemetry("HEARTBEAT"), got.put)
    pub = sender.declare_publisher(K.telemetry("HEARTBEAT"))
    try:
        wait_matching(pub)
        pub.put(b"\xfd sample")
        return got.get(timeout=WAIT_S).payload.to_bytes()
    finally:
        pub.undeclare()  # type: ignore[no-untyped-call]
        sub.undeclare()  # type: ignore[no-untyped-call]


def connects_and_exchanges(listener: LinkConfig, conn: LinkConfig) -> None:
    with open_session(listener) as a, open_session(conn) as b:
        wait_peers(a, b)
        assert exchange(a, b) == b"\xfd sample"


def refused(listener: LinkConfig, conn: LinkConfig) -> str:
    """The error of a client-mode connector the listener turns away."""
    with open_session(listener):
        t0 = time.monotonic()
        with pytest.raises(LinkSessionError, match="Unable to connect") as e:
            close_session(open_session(replace(conn, mode="client")))
        assert time.monotonic() - t0 < 3.0
    return str(e.value)


def drained(q: queue.Queue[zenoh.Sample]) -> list[tuple[str, bytes]]:
    out: list[tuple[str, bytes]] = []
    while True:
        try:
            s = q.get_nowait()
        except queue.Empty:
            return out
        out.append((str(s.key_expr), s.payload.to_bytes()))


# -- TLS -----------------------------------------------------------------------------

@needs_openssl
@pytest.mark.parametrize("host", ["127.0.0.1", "localhost"])
def test_tls_listener_and_client_exchange_a_sample(pki: Pki, host: str) -> None:
    listener = tls_listener(pki)
    z = zenoh_config(listener)
    assert z.get_json("transport/link/tls/listen_certificate") == f'"{pki.appliance.cert}"'
    assert z.get_json("transport/link/tls/verify_name_on_connect") == "true"
    connects_and_exchanges(listener, connector(listener, host=host, tls_root_ca=pki.ca.cert))


@needs_openssl
def test_tls_checks_the_ca_and_the_name_in_the_certificate(pki: Pki) -> None:
    listener = tls_listener(pki)
    refused(listener, connector(listener, tls_root_ca=pki.other_ca.cert))
    # a certificate of the right CA for another name: refused, unless told not to check
    wrong_name = tls_listener(pki, pki.elsewhere)
    refused(wrong_name, connector(wrong_name, tls_root_ca=pki.ca.cert))
    relaxed = connector(wrong_name, tls_root_ca=pki.ca.cert, tls_verify_name=False)
    assert zenoh_config(relaxed).get_json("transport/link/tls/verify_name_on_connect") \
        == "false"
    connects_and_exchanges(wrong_name, relaxed)


@needs_openssl
def test_a_missing_certificate_file_is_a_session_error(pki: Pki, tmp_path: Path) -> None:
    listener = replace(tls_listener(pki), tls_cert=str(tmp_path / "absent.pem"))
    with pytest.raises(LinkSessionError):
        close_session(open_session(listener))


# -- mTLS ----------------------------------------------------------------------------

@needs_openssl
def test_mtls_admits_a_client_certificate_of_the_ca_only(pki: Pki) -> None:
    listener = tls_listener(pki, tls_mtls=True)
    assert zenoh_config(listener).get_json("transport/link/tls/enable_mtls") == "true"
    good = connector(listener, tls_root_ca=pki.ca.cert, tls_cert=pki.alice.cert,
                     tls_key=pki.alice.key, tls_mtls=True)
    connects_and_exchanges(listener, good)
    no_cert = connector(listener, tls_root_ca=pki.ca.cert)
    refused(listener, no_cert)
    refused(listener, replace(good, tls_cert=pki.mallory.cert, tls_key=pki.mallory.key))
    # a peer (which retries instead of failing) without a certificate never gets in
    with open_session(listener) as a, open_session(no_cert):
        never(lambda: a.info.peers_zid(), 1.0, "a peer without a certificate got in")


# -- user / password ------------------------------------------------------------------

def pw_listener(users_file: str) -> LinkConfig:
    return LinkConfig(listen=(f"tcp/127.0.0.1:{free_port()}",),
                      auth_dictionary_file=users_file)


def test_right_credentials_connect_and_exchange(users_file: str) -> None:
    listener = pw_listener(users_file)
    z = zenoh_config(listener)
    assert z.get_json("transport/auth/usrpwd/dictionary_file") == f'"{users_file}"'
    connects_and_exchanges(listener, connector(listener, user="alice", password="wonderland"))


@pytest.mark.parametrize(("user", "password"), [
    ("alice", "not-wonderland"), ("eve", "wonderland"), (None, None)])
def test_wrong_or_missing_credentials_are_refused(users_file: str, user: str | None,
                                                   password: str | None) -> None:
    listener = pw_listener(users_file)
    message = refused(listener, connector(listener, user=user, password=password))
    assert "wonderland" not in message


def test_credentials_need_a_listener_with_a_dictionary() -> None:
    listener = LinkConfig(listen=(f"tcp/127.0.0.1:{free_port()}",))
    refused(listener, connector(listener, user="alice", password="wonderland"))


@pytest.mark.parametrize(("text", "why"), [
    ("alice:wonderland\n# staff\n", "line 2"),
    ("alice\n", "line 1"),
    ("alice:\n", "line 1"),
    (":secret\n", "line 1"),
    ("\n\n", "lists no user"),
])
def test_a_bad_dictionary_is_named_before_opening(tmp_path: Path, text: str, why: str) -> None:
    path = tmp_path / "users"
    path.write_text(text)
    cfg = LinkConfig(listen=("tcp/127.0.0.1:7447",), auth_dictionary_file=str(path))
    with pytest.raises(ConfigError, match=why) as e:
        zenoh_config(cfg)
    assert e.value.key == "link.auth_dictionary_file"
    assert "secret" not in str(e.value) and "wonderland" not in str(e.value)


def test_dictionary_rules_follow_zenoh(tmp_path: Path) -> None:
    path = tmp_path / "users"
    path.write_text("alice:a:b\r\n\nbob:builder")  # split at the first ':'; CRLF; no final \n
    assert check_dictionary(str(path)) == ["alice", "bob"]
    with pytest.raises(ConfigError, match="cannot read") as e:
        check_dictionary(str(tmp_path / "absent"))
    assert e.value.key == "link.auth_dictionary_file"


@pytest.mark.parametrize(("kwargs", "key"), [
    ({"auth_dictionary_file": "/etc/users"}, "link.auth_dictionary_file"),  # no listener
    ({"listen": ("tcp/127.0.0.1:1",), "auth_dictionary_file": ""}, "link.auth_dictionary_file"),
    ({"access_control_file": ""}, "link.access_control_file"),
    ({"tls_root_ca": ""}, "link.tls_root_ca"),
    ({"user": "a:b", "password": "x"}, "link.user"),
    ({"user": "alice", "password": ""}, "link.password"),
])
def test_new_link_settings_name_their_key(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as e:
        LinkConfig(**kwargs)  # type: ignore[arg-type]
    assert e.value.key == key


# -- access control: the file ----------------------------------------------------------

def test_the_acl_example_is_valid_for_zenoh() -> None:
    z = zenoh_config(LinkConfig(access_control_file=str(ACL_EXAMPLE)))
    assert z.get_json("access_control/enabled") == "true"
    assert z.get_json("access_control/default_permission") == '"deny"'


@pytest.mark.parametrize(("text", "why"), [
    ('{default_permission: "deny", rules: [], subjects: [], policies: []}', "enabled: true"),
    ("{enabled: true}", "no rules, subjects, policies"),
    ("{access_control: {enabled: true}}", "without the 'access_control:'"),
    ('{enabled: true, rules: [{id: "r", messages: ["post"]}]}', "not a zenoh access_control"),
    ("{enabled: true,", "not a zenoh access_control"),
])
def test_a_bad_acl_file_is_named_before_opening(tmp_path: Path, text: str, why: str) -> None:
    path = tmp_path / "acl.json5"
    path.write_text(text)
    with pytest.raises(ConfigError, match=why) as e:
        zenoh_config(LinkConfig(access_control_file=str(path)))
    assert e.value.key == "link.access_control_file"
    with pytest.raises(ConfigError, match="cannot read"):
        zenoh_config(LinkConfig(access_control_file=str(tmp_path / "absent.json5")))


# -- access control: on loopback ---------------------------------------------------------

def acl_appliance(users_file: str, acl: Path = ACL_EXAMPLE, **kw: object) -> LinkConfig:
    return LinkConfig(device=DEVICE, listen=(f"tcp/127.0.0.1:{free_port()}",),
                      auth_dictionary_file=users_file, access_control_file=str(acl),
                      **kw)  # type: ignore[arg-type]


class Heard:
    """Payloads a subscriber callback appended (zenoh threads), and a condition to wait on."""

    def __init__(self) -> None:
        self.payloads: list[bytes] = []
        self.samples: list[zenoh.Sample] = []
        self._cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.samples.append(sample)
            self.payloads.append(sample.payload.to_bytes())
            self._cond.notify_all()

    def wait(self, pred: Callable[[], bool], timeout: float) -> bool:
        """Whether ``pred()`` (on what was heard) held within ``timeout`` s."""
        with self._cond:
            return self._cond.wait_for(pred, timeout)


Declared = zenoh.Subscriber | zenoh.Publisher | zenoh.LivelinessToken  # type: ignore[type-arg]


class AclScene:
    """The appliance's session under the ACL, and two logged-in peers: alice (an operator
    the ACL names) and mallory (a valid login the ACL does not name)."""

    def __init__(self, app: zenoh.Session, alice: zenoh.Session, mallory: zenoh.Session) -> None:
        self.app, self.alice, self.mallory = app, alice, mallory
        self.commands, self.app_telemetry, self.presence = Heard(), Heard(), Heard()
        self.alice_telemetry, self.mallory_telemetry = Heard(), Heard()
        self.declared: list[Declared] = []
        self.declare(app.declare_subscriber(K.cmd, self.commands))
        self.declare(app.declare_subscriber(K.telemetry_all, self.app_telemetry))
        self.declare(app.liveliness().declare_subscriber(keys.operators_presence(),
                                                         self.presence, history=True))
        self.declare(alice.declare_subscriber(keys.telemetry_monitor(), self.alice_telemetry))
        self.declare(mallory.declare_subscriber(keys.telemetry_monitor(),
                                                self.mallory_telemetry))
        self.declare(alice.liveliness().declare_token(keys.operator_presence("alice")))
        self.declare(mallory.liveliness().declare_token(keys.operator_presence("mallory")))

    def declare(self, d: Declared) -> Declared:
        self.declared.append(d)
        return d

    def heartbeat_until_alice_hears(self, pub: zenoh.Publisher) -> None:
        """Publish until alice has one (the appliance's own telemetry subscriber makes
        the publisher match before alice's subscription may have arrived, so matching
        cannot say when hers did): each put, then a short wait for her to hear it."""
        deadline = time.monotonic() + WAIT_S
        while True:
            pub.put(b"appliance: heartbeat")
            if self.alice_telemetry.wait(
                    lambda: b"appliance: heartbeat" in self.alice_telemetry.payloads, 0.05):
                return
            assert time.monotonic() < deadline, "no telemetry reached alice"

    def denied_arrived(self) -> bool:
        """Whether anything the example ACL denies got through: a command but alice's
        one, telemetry but the appliance's own, any to mallory, a presence but alice's."""
        return (self.commands.payloads[1:] != [] or bool(self.mallory_telemetry.payloads)
                or any(p != b"appliance: heartbeat" for p in self.app_telemetry.payloads)
                or any(str(s.key_expr) != keys.operator_presence("alice")
                       for s in self.presence.samples))

    def heard(self) -> str:
        return (f"commands {self.commands.payloads}, appliance telemetry "
                f"{set(self.app_telemetry.payloads)}, mallory's {self.mallory_telemetry.payloads}"
                f", presence {[str(s.key_expr) for s in self.presence.samples]}")

    def close(self) -> None:
        for d in reversed(self.declared):
            d.undeclare()


@pytest.fixture
def acl_scene(users_file: str) -> Iterator[Callable[[Path], AclScene]]:
    scenes: list[AclScene] = []
    sessions: list[zenoh.Session] = []

    def make(acl: Path) -> AclScene:
        app_cfg = acl_appliance(users_file, acl)
        sessions.append(open_session(app_cfg))
        for user in ("alice", "mallory"):
            sessions.append(open_session(connector(app_cfg, user=user, password=USERS[user])))
        app = sessions[-3]
        wait_for(lambda: len(app.info.peers_zid()) == 2, WAIT_S, "two peers")
        scenes.append(AclScene(*sessions[-3:]))
        return scenes[-1]

    try:
        yield make
    finally:
        for scene in scenes:
            scene.close()
        for s in reversed(sessions):
            close_session(s)


def test_the_acl_lets_operators_command_and_watch_and_denies_the_rest(
        acl_scene: Callable[[Path], AclScene]) -> None:
    sc = acl_scene(ACL_EXAMPLE)
    alice_cmd = sc.declare(sc.alice.declare_publisher(K.cmd))
    mallory_cmd = sc.declare(sc.mallory.declare_publisher(K.cmd))
    heartbeat = sc.declare(sc.app.declare_publisher(K.telemetry("HEARTBEAT")))
    assert isinstance(alice_cmd, zenoh.Publisher) and isinstance(mallory_cmd, zenoh.Publisher)
    assert isinstance(heartbeat, zenoh.Publisher)
    # allowed: alice sees the appliance's command subscriber (its egress declaration)
    # and her command arrives; the appliance's telemetry reaches her; her presence is seen
    wait_matching(alice_cmd, what="the appliance's cmd subscriber, at alice")
    alice_cmd.put(b"alice: arm")
    # denied: mallory's commands (with and without a publisher), alice's forged telemetry
    mallory_cmd.put(b"mallory: arm")
    sc.mallory.put(K.cmd, b"mallory: arm again")
    sc.alice.put(K.telemetry("HEARTBEAT"), b"alice: forged")
    sc.heartbeat_until_alice_hears(heartbeat)
    assert sc.commands.wait(lambda: sc.commands.payloads == [b"alice: arm"], WAIT_S), \
        f"alice's command: heard {sc.commands.payloads}"
    assert sc.presence.wait(lambda: [str(s.key_expr) for s in sc.presence.samples]
                            == [keys.operator_presence("alice")], WAIT_S), "alice's presence"
    never(sc.denied_arrived, QUIET_S, lambda: f"something denied arrived: {sc.heard()}")
    assert sc.commands.payloads == [b"alice: arm"]
    assert not matching(mallory_cmd)  # she never learns of the subscriber
    assert set(sc.app_telemetry.payloads) == {b"appliance: heartbeat"}  # its own only
    assert sc.mallory_telemetry.payloads == []
    assert [str(s.key_expr) for s in sc.presence.samples] == [keys.operator_presence("alice")]


def test_without_its_egress_subscriber_rule_commands_silently_never_arrive(
        acl_scene: Callable[[Path], AclScene], tmp_path: Path) -> None:
    """The notes' pitfall, reproduced: drop the appliance's egress declare_subscriber on
    its cmd key from the example's policy, and an allowed operator's command vanishes."""
    text = ACL_EXAMPLE.read_text()
    entry = '"appliance-subscribes-commands", '
    assert text.count(entry) == 1
    crippled = tmp_path / "acl.json5"
    crippled.write_text(text.replace(entry, ""))
    sc = acl_scene(crippled)
    alice_cmd = sc.declare(sc.alice.declare_publisher(K.cmd))
    assert isinstance(alice_cmd, zenoh.Publisher)
    heartbeat = sc.declare(sc.app.declare_publisher(K.telemetry("HEARTBEAT")))
    assert isinstance(heartbeat, zenoh.Publisher)
    sc.heartbeat_until_alice_hears(heartbeat)  # the rest of the policy still works
    alice_cmd.put(b"alice: arm")
    sc.alice.put(K.cmd, b"alice: arm again")
    never(lambda: matching(alice_cmd) or sc.commands.payloads, QUIET_S,
          "alice's command (or its subscriber) reached the appliance")
    assert not matching(alice_cmd)
    assert sc.commands.payloads == []


# -- access control: the appliance's and the operator's real code ---------------------------

def _operator_sees(op: Operator, want: set[str], timeout: float) -> set[str]:
    seen: set[str] = set()
    with op.monitor([DEVICE]) as mon:
        deadline = time.monotonic() + timeout
        while not want <= seen and time.monotonic() < deadline:
            r = mon.get(0.05)
            if r is not None:
                seen.add(r.name)
    return seen


def _run_operators(app_cfg: LinkConfig, allowed: LinkConfig, denied: LinkConfig) -> None:
    with open_session(app_cfg) as s:
        app = FakeAppliance(s, DEVICE, rate_hz=20.0)
        try:
            app.event("booted")  # before any operator: only the history cache has it
            app.wait_published()
            with Operator(allowed, name="alice") as op:
                res = op.send_command(DEVICE, "arm", timeout=2.0)
                assert res.accepted, res.describe()
                want = {"HEARTBEAT", "QDD_PROBE_STATE", "QDD_EVENT"}
                assert _operator_sees(op, want, WAIT_S) >= want
            assert len(app.seen.commands) == 1
            with Operator(denied, name="mallory") as op:
                res = op.send_command(DEVICE, "arm", timeout=0.4, retries=1)
                assert res.outcome == "NO_ACK"
                assert _operator_sees(op, {"HEARTBEAT"}, QUIET_S) == set()
            assert len(app.seen.commands) == 1  # mallory's never arrived
        finally:
            app.close()


def test_the_acl_example_with_password_logins_and_the_real_operator(users_file: str) -> None:
    """FakeAppliance uses the real Outbox (events history through zenoh-ext's advanced
    publisher) and Operator the real monitor (advanced subscriber): the example allows
    all of what an operator named in it needs, and nothing to a login it does not name."""
    app_cfg = acl_appliance(users_file)
    _run_operators(app_cfg, connector(app_cfg, user="alice", password=USERS["alice"]),
                   connector(app_cfg, user="mallory", password=USERS["mallory"]))


@needs_openssl
def test_the_acl_example_with_certificate_names_over_mtls(pki: Pki) -> None:
    app_cfg = LinkConfig(device=DEVICE, listen=(f"tls/127.0.0.1:{free_port()}",),
                         tls_root_ca=pki.ca.cert, tls_cert=pki.appliance.cert,
                         tls_key=pki.appliance.key, tls_mtls=True,
                         access_control_file=str(ACL_EXAMPLE))

    def operator(pem: Pem) -> LinkConfig:
        return connector(app_cfg, tls_root_ca=pki.ca.cert, tls_cert=pem.cert,
                         tls_key=pem.key, tls_mtls=True)

    _run_operators(app_cfg, operator(pki.alice), operator(pki.eve))


# -- the [link] keys in an appliance configuration --------------------------------------------

def _without_link_tables(toml_text: str) -> str:
    out: list[str] = []
    skipping = False
    for line in toml_text.splitlines():
        header = line.split("#", 1)[0].strip()
        if header.startswith("["):
            skipping = header == "[link]" or header.startswith("[link.")
        if not skipping:
            out.append(line)
    return "\n".join(out) + "\n"


def test_the_secure_snippet_loads_as_the_link_section(tmp_path: Path, users_file: str) -> None:
    cfg_file = tmp_path / "appliance.toml"
    base = _without_link_tables((REPO / "configs" / "sim.toml").read_text())
    cfg_file.write_text(base + SECURE_SNIPPET.read_text())
    link = load_config(cfg_file, env={"QDD_LINK_AUTH_DICTIONARY_FILE": users_file}).link.session
    assert link.enabled and link.listen == ("tls/0.0.0.0:7447",)
    assert (link.tls_mtls, link.tls_verify_name) == (True, True)
    assert link.tls_cert == "/etc/qdd/tls/appliance.pem"
    assert link.auth_dictionary_file == users_file
    assert link.access_control_file == "configs/link-acl.json5"
    names = {f.name for f in fields(LinkConfig)}
    assert {"tls_verify_name", "auth_dictionary_file", "access_control_file"} <= names
    z = zenoh_config(replace(link, access_control_file=str(ACL_EXAMPLE)))
    assert z.get_json("transport/auth/usrpwd/dictionary_file") == f'"{users_file}"'
    assert z.get_json("access_control/enabled") == "true"
