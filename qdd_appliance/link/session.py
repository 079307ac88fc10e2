"""The link's zenoh session: :class:`LinkConfig`, the zenoh config it builds, opening.

:func:`zenoh_config` always turns multicast scouting off and listens only on
the configured endpoints (zenoh's peer default, ``tcp/[::]:0``, is replaced).
Two profiles:

- ``normal``: zenoh's defaults (open/accept timeout 10 s, lease 10 s);
- ``high-latency``: for 3-8 s one-way delay (measured through a delay proxy,
  ``shared/reference/zenoh-mavlink-notes.md``). The open handshake takes about
  two round trips (12 s at 3 s, 32 s at 8 s one way), beyond the 10 s default,
  and a 10 s lease drops a session whose keep-alives arrive 8 s late. Raised:
  :data:`HIGH_LATENCY`.

:func:`open_session` converts zenoh's errors into :class:`LinkSessionError`.

Security (zenoh 1.x; ``configs/link-secure.toml`` shows the ``[link]`` keys, and
``tests/test_link_security.py`` checks each on loopback):

- TLS: ``tls/HOST:PORT`` endpoints. A listener needs ``tls_cert`` and ``tls_key``
  (PEM; zenoh's ``listen_certificate`` / ``listen_private_key``); a connector needs
  ``tls_root_ca``, the CA that signed the listener's certificate
  (``root_ca_certificate``). The listener's
  certificate must name the host the connector dials in its subjectAltName
  (``IP:127.0.0.1``, ``DNS:localhost``, ...) unless ``tls_verify_name = false``
  (``verify_name_on_connect``; then any certificate of that CA will do). One
  ``tls_cert``/``tls_key`` pair serves both sides of a peer (it also becomes
  ``connect_certificate`` / ``connect_private_key``), so give it both ``serverAuth``
  and ``clientAuth`` when it is used for mTLS.
- mTLS: ``tls_mtls = true`` on both sides (``enable_mtls``), each with
  ``tls_root_ca``, ``tls_cert`` and ``tls_key``. The listener refuses a connector
  without a certificate, or with one its ``tls_root_ca`` did not sign.
- User/password: a connector sets ``user`` and ``password``
  (``transport/auth/usrpwd``); the listener sets ``auth_dictionary_file``
  (``dictionary_file``): one ``user:password`` per line, split at the first ``:``,
  blank lines allowed, no comments. A connector that is not in it, or has the wrong
  password, or none, is refused. zenoh refuses a connector that offers a password
  to a listener without a dictionary too: both sides must agree. This authenticates
  the session but does not encrypt it: use it over ``tls/``. Checked before the
  session opens (:class:`~qdd_appliance.errors.ConfigError` naming
  ``link.auth_dictionary_file`` and the line; never the password).
- Access control: ``access_control_file``, a JSON5 file with the value of zenoh's
  ``access_control`` setting (``enabled``, ``default_permission``, ``rules``,
  ``subjects``, ``policies``); ``configs/link-acl.json5`` is the appliance's
  example (default deny; operators may command, subscribe and declare presence).
  It acts inside this session, on each remote session: ``ingress`` is what a peer
  sends us, ``egress`` what we send it; operators need no ACL of their own. It is
  checked against zenoh's schema before the session opens; a file that does not
  say ``enabled: true`` is refused (an ACL that is silently off is worse than
  none), and so is one without all of ``rules``, ``subjects`` and ``policies``
  (zenoh would refuse to open).

  Limitations of zenoh 1.x's ACL: a subject matches a remote session by
  ``usernames`` (needs the dictionary), ``cert_common_names`` (needs mTLS),
  ``interfaces``, ``link_protocols`` or ``zids``; the values of one property are
  alternatives, but every property listed in a subject must match, so "a password
  user OR a certificate" takes two subjects. A wildcard declaration
  (``qdd/*/telemetry/**``) is allowed only if an allowed key expression includes
  all of it, so pinning the rules to one device makes operators name the device.
  ``**`` does not match ``@``-chunks: the events history (zenoh-ext's ``@adv``
  keys) needs its own rules, and the cache's replies are checked on the samples'
  own key (``qdd/<device>/events``) as well. Denied messages vanish without an
  error on either side, and with default deny the command receiver must also
  allow its *egress* ``declare_subscriber`` on ``qdd/<device>/cmd``, or operators
  never send a command. The rules are read once, at open.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Protocol

import zenoh

from ..config.link import LinkConfig as LinkConfig  # the settings, kept with the config
from ..config.link import Mode as Mode
from ..config.link import Profile as Profile
from ..errors import ConfigError, LinkError

#: zenoh config keys and values (ms) of the ``high-latency`` profile.
HIGH_LATENCY: dict[str, int] = {
    "transport/unicast/open_timeout": 60000,
    "transport/unicast/accept_timeout": 60000,
    "transport/link/tx/lease": 60000,
    "queries_default_timeout": 60000,
    "routing/interests/timeout": 60000,
}

class LinkSessionError(LinkError):
    """The zenoh session could not be opened."""


def _insert(cfg: zenoh.Config, key: str, value: object, *, link_key: str) -> None:
    try:
        cfg.insert_json5(key, json.dumps(value))
    except zenoh.ZError as e:
        raise ConfigError(f"zenoh rejects {key} = {value!r}: {e}", key=link_key) from e


def zenoh_config(cfg: LinkConfig) -> zenoh.Config:
    """The zenoh configuration for ``cfg``; multicast scouting is always off.

    Reads and checks ``auth_dictionary_file`` and ``access_control_file``: ConfigError
    naming the key when one is unreadable or invalid.
    """
    z = zenoh.Config()
    _insert(z, "mode", cfg.mode, link_key="link.mode")
    _insert(z, "scouting/multicast/enabled", False, link_key="link")
    _insert(z, "listen/endpoints", list(cfg.listen), link_key="link.listen")
    _insert(z, "connect/endpoints", list(cfg.connect), link_key="link.connect")
    _insert(z, "timestamping/enabled", cfg.timestamping, link_key="link.timestamping")
    if cfg.profile == "high-latency":
        for key, ms in HIGH_LATENCY.items():
            _insert(z, key, ms, link_key="link.profile")
    _insert_security(z, cfg)
    return z


def _insert_security(z: zenoh.Config, cfg: LinkConfig) -> None:
    tls = "transport/link/tls"
    if cfg.tls_root_ca is not None:
        _insert(z, f"{tls}/root_ca_certificate", cfg.tls_root_ca, link_key="link.tls_root_ca")
    if cfg.tls_cert is not None and cfg.tls_key is not None:
        for side in ("listen", "connect"):
            _insert(z, f"{tls}/{side}_certificate", cfg.tls_cert, link_key="link.tls_cert")
            _insert(z, f"{tls}/{side}_private_key", cfg.tls_key, link_key="link.tls_key")
    if cfg.tls_mtls:
        _insert(z, f"{tls}/enable_mtls", True, link_key="link.tls_mtls")
    _insert(z, f"{tls}/verify_name_on_connect", cfg.tls_verify_name,
            link_key="link.tls_verify_name")
    usrpwd = "transport/auth/usrpwd"
    if cfg.user is not None and cfg.password is not None:
        _insert(z, f"{usrpwd}/user", cfg.user, link_key="link.user")
        _insert(z, f"{usrpwd}/password", cfg.password, link_key="link.password")
    if cfg.auth_dictionary_file is not None:
        check_dictionary(cfg.auth_dictionary_file)
        _insert(z, f"{usrpwd}/dictionary_file", cfg.auth_dictionary_file,
                link_key="link.auth_dictionary_file")
    if cfg.access_control_file is not None:
        _insert_access_control(z, cfg.access_control_file)


def _read(path: str, *, key: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cannot read {path}: {e}", key=key) from e


def check_dictionary(path: str) -> list[str]:
    """The user names in a zenoh ``user:password`` dictionary file.

    Applies zenoh's own rules (split at the first ``:``, neither part empty, blank
    lines skipped), and refuses a file that names nobody; errors name the line, never
    a password.
    """
    key = "link.auth_dictionary_file"
    users: list[str] = []
    for n, line in enumerate(_read(path, key=key).split("\n"), start=1):
        line = line.removesuffix("\r")
        if not line:
            continue
        user, colon, password = line.partition(":")
        if not colon or not user or not password:
            raise ConfigError(f"{path} line {n}: not 'user:password' (no comments; neither "
                              "part empty)", key=key)
        users.append(user)
    if not users:
        raise ConfigError(f"{path} lists no user: nobody could connect", key=key)
    return users


def _insert_access_control(z: zenoh.Config, path: str) -> None:
    key = "link.access_control_file"
    text = _read(path, key=key)
    try:
        z.insert_json5("access_control", text)
    except zenoh.ZError as e:
        hint = (" (the file holds the value of access_control, without the "
                "'access_control:' around it)" if "`access_control`" in str(e) else "")
        raise ConfigError(f"{path} is not a zenoh access_control value{hint}: {e}",
                          key=key) from e
    if json.loads(z.get_json("access_control/enabled")) is not True:
        raise ConfigError(f"{path} does not say 'enabled: true': access control would be "
                          "off", key=key)
    missing = [part for part in ("rules", "subjects", "policies")
               if json.loads(z.get_json(f"access_control/{part}")) is None]
    if missing:
        raise ConfigError(f"{path} has no {', '.join(missing)}: zenoh needs all three lists "
                          "(they may be empty)", key=key)


#: a peer that connects first waits this long for its endpoints to answer (below)
FIRST_CONNECT_MS = 500


def _connects_first(cfg: LinkConfig) -> bool:
    """A peer of the normal profile that connects somewhere opens with zenoh's open
    returning once every endpoint is connected (``connect/exit_on_failure`` with
    ``connect/timeout_ms``, failing after :data:`FIRST_CONNECT_MS` if one is not). A plain
    peer's open instead always waits out its scouting delay (0.5 s), and without that
    wait the first put can leave before the connection is up (measured on loopback:
    2-3 ms and every first put delivered, against 2-503 ms). If it fails, the plain
    config opens as before and keeps retrying in the background."""
    return cfg.mode == "peer" and bool(cfg.connect) and cfg.profile == "normal"


def _first_connect(z: zenoh.Config) -> zenoh.Config:
    """``z`` for the first try of :func:`_connects_first` (changed in place)."""
    _insert(z, "connect/timeout_ms", FIRST_CONNECT_MS, link_key="link.connect")
    _insert(z, "connect/exit_on_failure", True, link_key="link.connect")
    return z


def open_session(cfg: LinkConfig) -> zenoh.Session:
    """Open a zenoh session for ``cfg``; close it (or use ``with``) when done.

    Raises :class:`LinkSessionError` when zenoh cannot open it (a port in use,
    a client that cannot reach its router or is refused by it, bad TLS files), and
    ConfigError for a bad dictionary or access-control file (:func:`zenoh_config`).
    """
    z = zenoh_config(cfg)
    if _connects_first(cfg):
        with contextlib.suppress(zenoh.ZError):
            return zenoh.open(_first_connect(z))
        z = zenoh_config(cfg)  # (only when the first try failed: the plain config again)
    try:
        return zenoh.open(z)
    except zenoh.ZError as e:
        raise LinkSessionError(
            f"cannot open the zenoh session ({cfg.mode}, listen {list(cfg.listen)}, "
            f"connect {list(cfg.connect)}): {e}") from e


class _Undeclarable(Protocol):
    def undeclare(self) -> object: ...


class _Closable(Protocol):
    def close(self) -> object: ...


def undeclare(entity: _Undeclarable | None) -> None:
    """Undeclare a zenoh entity, ignoring zenoh's errors (it may be gone already)."""
    if entity is not None:
        with contextlib.suppress(zenoh.ZError):
            entity.undeclare()


def close_session(session: _Closable) -> None:
    """Close a zenoh session, ignoring zenoh's errors."""
    with contextlib.suppress(zenoh.ZError):
        session.close()


def matching(publisher: zenoh.Publisher) -> bool:
    """Whether a subscriber matches ``publisher`` (the stub says bool; it is a MatchingStatus)."""
    status: object = publisher.matching_status
    return bool(getattr(status, "matching", status))
