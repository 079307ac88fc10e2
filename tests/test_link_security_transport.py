"""The link's transport security on loopback: TLS, mTLS, user/password, and their settings.

Helpers and the pki and users_file fixtures: tests/securityhelp.py.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import pytest

from qdd_appliance.config.app import load_config
from qdd_appliance.errors import ConfigError
from qdd_appliance.link.session import (
    LinkConfig,
    LinkSessionError,
    check_dictionary,
    close_session,
    open_session,
    zenoh_config,
)

from .delayproxy import free_port
from .securityhelp import (
    ACL_EXAMPLE,
    REPO,
    SECURE_SNIPPET,
    Pki,
    connector,
    connects_and_exchanges,
    needs_openssl,
    pki_fixture,  # noqa: F401 (the pki fixture)
    refused,
    tls_listener,
    users_file_fixture,  # noqa: F401 (the users_file fixture)
)
from .waiting import never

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
