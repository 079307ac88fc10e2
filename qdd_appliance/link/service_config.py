"""The link service's settings: :class:`LinkServiceConfig`, validated on construction.

Every problem raises :class:`~qdd_appliance.errors.ConfigError` naming ``link.<key>``.
The zenoh side (endpoints, profile, TLS) is :class:`~.session.LinkConfig`; these are
the MAVLink side: ids, rates, timeouts, buffer sizes, signing and the parameter store.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, SignatureError
from .frames import DEFAULT_MAX_AGE_S, SigningConfig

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
    ring_capacity: int = 256  # probe-state samples between the loop and the publisher
    event_capacity: int = 1024  # state machine events waiting to be published
    outbox_capacity: int = 512  # frames waiting for zenoh
    events_history: int = 64  # events kept for late joiners (zenoh publisher cache)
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
        _number_in(self, "probe_rate_hz", 0.0, 1000.0, low_open=True)
        _number_in(self, "status_rate_hz", 0.0, 50.0, low_open=True)
        _number_in(self, "high_latency_period_s", 0.0, 3600.0)
        _number_in(self, "operator_timeout_s", 0.0, 3600.0, low_open=True)
        _number_in(self, "operator_timeout_high_latency_s", 0.0, 86400.0, low_open=True)
        _number_in(self, "command_timeout_s", 0.0, 600.0, low_open=True)
        _number_in(self, "max_command_ahead_s", 0.0, 86400.0, low_open=True)
        _number_in(self, "signing_max_age_s", 0.0, DEFAULT_MAX_AGE_S, low_open=True)
        if not isinstance(self.require_operator, bool):
            raise ConfigError(f"must be true or false, got {self.require_operator!r}",
                              key="link.require_operator")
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
