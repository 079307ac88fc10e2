"""The link service's settings: :class:`LinkServiceConfig`, validated on construction.

Every problem raises :class:`~qdd_appliance.errors.ConfigError` naming ``link.<key>``.
The zenoh side (endpoints, profile, TLS) is :class:`~.session.LinkConfig`; these are
the MAVLink side: ids, rates, timeouts, buffer sizes, signing and the parameter store.
"""

from __future__ import annotations

import hashlib
import ipaddress
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ..errors import ConfigError, SignatureError

OPERATOR_SUBTREE = "operator"
KEY_CHUNK = re.compile(r"[A-Za-z0-9_-]+")


def validate_chunk(name: str, *, key: str) -> str:
    """Return ``name`` if it is one safe key chunk; else ConfigError naming ``key``."""
    if not isinstance(name, str) or not KEY_CHUNK.fullmatch(name):
        raise ConfigError(
            f"{name!r} is not a valid name: use one or more of A-Z a-z 0-9 _ - "
            "(no '/', '*', '$', spaces or empty names)", key=key)
    return name


def validate_device(name: str) -> str:
    """Return a valid device name; ConfigError naming ``link.device`` otherwise."""
    validate_chunk(name, key="link.device")
    if name == OPERATOR_SUBTREE:
        raise ConfigError(f"{name!r} is reserved for operator keys", key="link.device")
    return name

#: Frames signed longer ago than this (against our clock) are refused.
DEFAULT_MAX_AGE_S = 60.0

_DEVICE_KEY_LABEL = b"qdd-appliance link device key v1\x00"


def device_key(secret: bytes, device: str, system_id: int) -> bytes:
    """The signing key of one device: SHA-256 over a label, the shared ``secret``, the
    device name (``link.device``) and the appliance's MAVLink system id. Operators
    derive it from the same three; a frame signed for ``bed-2`` fails at ``qdd``."""
    if not 1 <= system_id <= 255:
        raise SignatureError(f"system id {system_id} is not in 1..255")
    return hashlib.sha256(_DEVICE_KEY_LABEL + secret + device.encode("utf-8") + b"\x00"
                          + bytes((system_id,))).digest()

@dataclass(frozen=True, slots=True)
class SigningConfig:
    """A MAVLink 2 signing key, the link id we sign with, and the age limit for frames."""

    secret_key: bytes
    link_id: int = 0
    max_age_s: float = DEFAULT_MAX_AGE_S

    def __post_init__(self) -> None:
        if not isinstance(self.secret_key, bytes) or len(self.secret_key) != 32:
            raise SignatureError("the MAVLink signing key must be exactly 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise SignatureError(f"signing link id {self.link_id} is not in 0..255")
        # pymavlink's own check (run after ours) refuses new streams older than 60 s
        if not (math.isfinite(self.max_age_s) and 0 < self.max_age_s <= DEFAULT_MAX_AGE_S):
            raise SignatureError(f"signing max_age_s {self.max_age_s} is not in (0, 60]")

    def __repr__(self) -> str:  # never print the key
        return f"SigningConfig(secret_key=<32 bytes>, link_id={self.link_id}, " \
               f"max_age_s={self.max_age_s})"

    def for_device(self, device: str, system_id: int) -> SigningConfig:
        """The same settings with the device's own key (:func:`device_key`)."""
        return SigningConfig(device_key(self.secret_key, device, system_id),
                             link_id=self.link_id, max_age_s=self.max_age_s)

Mode = Literal["peer", "client"]
Profile = Literal["normal", "high-latency"]

_ENDPOINT = re.compile(r"[a-z][a-z0-9]*/\S+")
_PATHS = ("tls_root_ca", "tls_cert", "tls_key", "auth_dictionary_file", "access_control_file")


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
    #: the listener's certificate must name the host dialled (zenoh's default).
    tls_verify_name: bool = True
    user: str | None = None
    password: str | None = None
    #: ``user:password`` lines; the users a listener admits.
    auth_dictionary_file: str | None = None
    #: zenoh's ``access_control`` value (JSON5), e.g. ``configs/link-acl.json5``.
    access_control_file: str | None = None
    #: zenoh timestamps on samples; the events history cache needs them.
    timestamping: bool = True
    #: listen beyond loopback without TLS and MAVLink signing (logged loudly at start)
    insecure: bool = False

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
        for field in _PATHS:
            if getattr(self, field) == "":
                raise ConfigError("must be a file path, not empty", key=f"link.{field}")
        self._check_tls()
        self._check_auth()

    def _check_auth(self) -> None:
        if (self.user is None) != (self.password is None):
            raise ConfigError("user and password go together",
                              key="link.password" if self.password is None else "link.user")
        if self.user == "" or (self.user is not None and ":" in self.user):
            raise ConfigError("a user name must be non-empty and without ':'", key="link.user")
        if self.password == "":
            raise ConfigError("a password must not be empty", key="link.password")
        if self.auth_dictionary_file is not None and not self.listen:
            raise ConfigError("the dictionary admits incoming sessions: it needs a listen "
                              "endpoint", key="link.auth_dictionary_file")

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

#: where the appliance listens when ``[link]`` names no endpoint: zenoh's usual port, on
#: loopback, which every far-end tool dials by default
DEFAULT_LISTEN = ("tcp/127.0.0.1:7447",)


def is_local(endpoint: str) -> bool:
    """Whether a zenoh endpoint is reachable from this host only (loopback addresses,
    ``localhost``, Unix sockets). ``0.0.0.0`` and any name but ``localhost`` are not."""
    proto, _, addr = endpoint.partition("/")
    if proto.startswith("unixsock"):
        return True
    host = addr.split("#", 1)[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposure_problems(session: LinkConfig, service: LinkServiceConfig
                      ) -> list[tuple[str, str]]:
    """What keeps a listening appliance from being reachable beyond this host safely, as
    (key, problem): every non-loopback listen endpoint needs TLS (``tls/`` or ``quic/``
    with ``tls_cert`` and ``tls_key``) and MAVLink signing (``signing_key`` or
    ``signing_key_file``), unless ``insecure = true`` says otherwise."""
    if not session.enabled or session.insecure:
        return []
    exposed = [ep for ep in session.listen if not is_local(ep)]
    if not exposed:
        return []
    out = []
    plain = [ep for ep in exposed if not ep.startswith(("tls/", "quic/"))]
    if plain:
        out.append(("link.listen", f"{', '.join(plain)} is reachable beyond this host without "
                    "TLS: use a tls/ endpoint with tls_cert and tls_key (configs/"
                    "link-secure.toml), listen on 127.0.0.1, or set link.insecure = true"))
    if service.signing_key is None and service.signing_key_file is None:
        out.append(("link.signing_key", f"listening on {', '.join(exposed)} needs MAVLink "
                    "signing (signing_key or signing_key_file): without it anyone who "
                    "reaches the address can arm the motor; or set link.insecure = true"))
    return out


_HEX_KEY = re.compile(r"[0-9A-Fa-f]{64}")


@dataclass(frozen=True)
class LinkServiceConfig:
    """The ``[link]`` keys of the appliance's MAVLink side; defaults in the fields."""

    system_id: int = 1  # our MAVLink sysid / compid (MAV_COMP_ID_USER1 = 25)
    component_id: int = 25
    probe_rate_hz: float = 100.0  # QDD_PROBE_STATE, decimated from the loop by time
    status_rate_hz: float = 1.0  # HEARTBEAT, SYS_STATUS, QDD_LOOP_STATS
    high_latency_period_s: float = 10.0  # QDD_HIGH_LATENCY every so often; 0: never
    operator_timeout_s: float = 5.0  # no operator heartbeat this long: link lost (normal)
    operator_timeout_high_latency_s: float = 120.0  # the same, profile high-latency
    require_operator: bool = False  # link not ok until an operator has appeared
    #: a FAULT holds the run at zero current for an operator's reset (true), or ends it
    #: with exit 1 as without the link (false: the sim demo and its tests)
    hold_fault: bool = True
    ring_capacity: int = 256  # probe-state samples between the loop and the publisher
    event_capacity: int = 1024  # state machine events waiting to be published
    outbox_capacity: int = 512  # frames waiting for zenoh
    events_history: int = 64  # events kept for late joiners (zenoh publisher cache)
    event_log: int = 1024  # events the eventlog queryable answers from (the latest)
    command_memory: int = 256  # answered commands remembered (exactly-once)
    command_timeout_s: float = 2.0  # a command the loop has not answered: FAILED
    max_command_ahead_s: float = 3600.0  # expiries further ahead are refused
    signing_key: str | None = None  # 64 hex digits; or signing_key_file
    signing_key_file: str | None = None  # 32 raw bytes, or 64 hex digits
    signing_link_id: int = 0
    signing_max_age_s: float = DEFAULT_MAX_AGE_S
    params_path: str | None = None  # the persisted parameter store (TOML); None: none
    #: signing timestamps and answered request ids, kept across restarts (JSON); None:
    #: beside params_path (``<stem>.replay.json``), or not kept without one
    replay_state_path: str | None = None

    def __post_init__(self) -> None:
        for name in ("system_id", "component_id"):
            _int_in(self, name, 1, 255)
        _int_in(self, "signing_link_id", 0, 255)
        for name in ("ring_capacity", "event_capacity", "outbox_capacity", "command_memory"):
            _int_in(self, name, 1, 1_000_000)
        _int_in(self, "events_history", 0, 100_000)
        _int_in(self, "event_log", 1, 100_000)
        _number_in(self, "probe_rate_hz", 0.0, 1000.0, low_open=True)
        _number_in(self, "status_rate_hz", 0.0, 50.0, low_open=True)
        _number_in(self, "high_latency_period_s", 0.0, 3600.0)
        _number_in(self, "operator_timeout_s", 0.0, 3600.0, low_open=True)
        _number_in(self, "operator_timeout_high_latency_s", 0.0, 86400.0, low_open=True)
        _number_in(self, "command_timeout_s", 0.0, 600.0, low_open=True)
        _number_in(self, "max_command_ahead_s", 0.0, 86400.0, low_open=True)
        _number_in(self, "signing_max_age_s", 0.0, DEFAULT_MAX_AGE_S, low_open=True)
        for flag in ("require_operator", "hold_fault"):
            if not isinstance(getattr(self, flag), bool):
                raise ConfigError(f"must be true or false, got {getattr(self, flag)!r}",
                                  key=f"link.{flag}")
        if self.signing_key is not None and self.signing_key_file is not None:
            raise ConfigError("give signing_key or signing_key_file, not both",
                              key="link.signing_key_file")
        if self.signing_key is not None and not (
                isinstance(self.signing_key, str) and _HEX_KEY.fullmatch(self.signing_key)):
            raise ConfigError("must be 64 hex digits (a 32-byte key)", key="link.signing_key")
        for name in ("signing_key_file", "params_path", "replay_state_path"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or not value.strip()):
                raise ConfigError(f"must be a path, got {value!r}", key=f"link.{name}")

    def operator_timeout(self, profile: str) -> float:
        """The operator heartbeat timeout for a link profile."""
        if profile == "high-latency":
            return self.operator_timeout_high_latency_s
        return self.operator_timeout_s

    def replay_path(self) -> str | None:
        """Where the replay state is kept (:mod:`.replay`); None: nowhere."""
        if self.replay_state_path:
            return self.replay_state_path
        if not self.params_path:
            return None
        p = Path(self.params_path)
        return str(p.with_name(f"{p.stem}.replay.json"))

    def signing(self) -> SigningConfig | None:
        """The signing configuration, reading the key file if one is named; None when
        no key is configured. ConfigError names the key at fault."""
        if self.signing_key is not None:
            key, where = bytes.fromhex(self.signing_key), "link.signing_key"
        elif self.signing_key_file is not None:
            key, where = _read_key(self.signing_key_file), "link.signing_key_file"
        else:
            return None
        try:
            return SigningConfig(key, link_id=self.signing_link_id,
                                 max_age_s=self.signing_max_age_s)
        except SignatureError as exc:  # pragma: no cover - checked above
            raise ConfigError(str(exc), key=where) from exc

    def __repr__(self) -> str:  # never print a key
        shown = "<64 hex digits>" if self.signing_key is not None else "None"
        return (f"LinkServiceConfig(system_id={self.system_id}, component_id="
                f"{self.component_id}, probe_rate_hz={self.probe_rate_hz}, signing_key="
                f"{shown}, signing_key_file={self.signing_key_file!r}, params_path="
                f"{self.params_path!r}, replay_state_path={self.replay_state_path!r}, ...)")


def _read_key(path: str) -> bytes:
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read the signing key: {exc}",
                          key="link.signing_key_file") from exc
    if len(raw) == 32:
        return raw
    text = raw.decode("ascii", errors="replace").strip()
    if _HEX_KEY.fullmatch(text):
        return bytes.fromhex(text)
    raise ConfigError(f"{path}: must hold 32 bytes or 64 hex digits, holds {len(raw)} bytes",
                      key="link.signing_key_file")


def _int_in(cfg: LinkServiceConfig, name: str, lo: int, hi: int) -> None:
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"must be a whole number in {lo} .. {hi}, got {value!r}",
                          key=f"link.{name}")


def _number_in(cfg: LinkServiceConfig, name: str, lo: float, hi: float, *,
               low_open: bool = False) -> None:
    value = getattr(cfg, name)
    ok = (not isinstance(value, bool) and isinstance(value, int | float)
          and math.isfinite(value) and (value > lo if low_open else value >= lo)
          and value <= hi)
    if not ok:
        side = "above" if low_open else "at least"
        raise ConfigError(f"must be a number {side} {lo:g} and at most {hi:g}, got {value!r}",
                          key=f"link.{name}")


__all__ = ["LinkServiceConfig"]
