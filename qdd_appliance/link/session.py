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
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Literal

import zenoh

from ..errors import ConfigError, LinkError
from .keys import validate_device

Mode = Literal["peer", "client"]
Profile = Literal["normal", "high-latency"]

#: zenoh config keys and values (ms) of the ``high-latency`` profile.
HIGH_LATENCY: dict[str, int] = {
    "transport/unicast/open_timeout": 60000,
    "transport/unicast/accept_timeout": 60000,
    "transport/link/tx/lease": 60000,
    "queries_default_timeout": 60000,
    "routing/interests/timeout": 60000,
}

_ENDPOINT = re.compile(r"[a-z][a-z0-9]*/\S+")


class LinkSessionError(LinkError):
    """The zenoh session could not be opened."""


@dataclass(frozen=True)
class LinkConfig:
    """The ``[link]`` settings; validated on construction (ConfigError names the key)."""

    enabled: bool = False
    device: str = "qdd"
    mode: Mode = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    profile: Profile = "normal"
    tls_root_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    tls_mtls: bool = False
    user: str | None = None
    password: str | None = None
    #: zenoh timestamps on samples; the events history cache needs them.
    timestamping: bool = True

    def __post_init__(self) -> None:
        validate_device(self.device)
        if self.mode not in ("peer", "client"):
            raise ConfigError(f"mode must be 'peer' or 'client', not {self.mode!r}",
                              key="link.mode")
        if self.profile not in ("normal", "high-latency"):
            raise ConfigError(
                f"profile must be 'normal' or 'high-latency', not {self.profile!r}",
                key="link.profile")
        for field in ("listen", "connect"):
            for ep in getattr(self, field):
                if not isinstance(ep, str) or not _ENDPOINT.fullmatch(ep):
                    raise ConfigError(f"{ep!r} is not an endpoint like 'tcp/127.0.0.1:7447'",
                                      key=f"link.{field}")
        if self.mode == "client" and not self.connect:
            raise ConfigError("a client needs at least one endpoint to connect to",
                              key="link.connect")
        self._check_tls()
        if (self.user is None) != (self.password is None):
            raise ConfigError("user and password go together",
                              key="link.password" if self.password is None else "link.user")

    def _check_tls(self) -> None:
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ConfigError("tls_cert and tls_key go together",
                              key="link.tls_key" if self.tls_key is None else "link.tls_cert")
        if self.tls_mtls and (self.tls_cert is None or self.tls_root_ca is None):
            raise ConfigError("mutual TLS needs tls_root_ca, tls_cert and tls_key",
                              key="link.tls_mtls")
        listens_tls = any(ep.startswith(("tls/", "quic/")) for ep in self.listen)
        if listens_tls and self.tls_cert is None:
            raise ConfigError("a tls/ or quic/ listen endpoint needs tls_cert and tls_key",
                              key="link.tls_cert")


def _insert(cfg: zenoh.Config, key: str, value: object, *, link_key: str) -> None:
    try:
        cfg.insert_json5(key, json.dumps(value))
    except zenoh.ZError as e:
        raise ConfigError(f"zenoh rejects {key} = {value!r}: {e}", key=link_key) from e


def zenoh_config(cfg: LinkConfig) -> zenoh.Config:
    """The zenoh configuration for ``cfg``; multicast scouting is always off."""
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
    if cfg.user is not None and cfg.password is not None:
        _insert(z, "transport/auth/usrpwd/user", cfg.user, link_key="link.user")
        _insert(z, "transport/auth/usrpwd/password", cfg.password, link_key="link.password")


def open_session(cfg: LinkConfig) -> zenoh.Session:
    """Open a zenoh session for ``cfg``; close it (or use ``with``) when done.

    Raises :class:`LinkSessionError` when zenoh cannot open it (a port in use,
    a client that cannot reach its router, bad TLS files).
    """
    z = zenoh_config(cfg)
    try:
        return zenoh.open(z)
    except zenoh.ZError as e:
        raise LinkSessionError(
            f"cannot open the zenoh session ({cfg.mode}, listen {list(cfg.listen)}, "
            f"connect {list(cfg.connect)}): {e}") from e
