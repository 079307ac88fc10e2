"""The link's access control: the shipped ACL example, checked and then enforced on loopback.

Helpers and the pki and users_file fixtures: tests/securityhelp.py.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from qdd_appliance.errors import ConfigError
from qdd_appliance.link import keys
from qdd_appliance.link.session import (
    LinkConfig,
    close_session,
    matching,
    open_session,
    zenoh_config,
)
from qdd_appliance.link.station.operator import Operator

from .certs import Pem
from .delayproxy import free_port
from .linkfake import FakeAppliance
from .securityhelp import (
    ACL_EXAMPLE,
    DEVICE,
    QUIET_S,
    USERS,
    K,
    Pki,
    connector,
    needs_openssl,
    pki_fixture,  # noqa: F401 (the pki fixture)
    users_file_fixture,  # noqa: F401 (the users_file fixture)
)
from .waiting import WAIT_S, never, wait_for, wait_matching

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
