"""The link's zenoh key space, as pure functions over validated names.

For a device named ``D`` (``link.device``):

==============================  ===============================================
``qdd/D/telemetry/<MSGNAME>``   one key per MAVLink message type, e.g.
                                ``HEARTBEAT``, ``QDD_PROBE_STATE``; best effort
``qdd/D/events``                state changes and faults; reliable, with history
                                for late joiners
``qdd/D/cmd``                   operator -> appliance frames (COMMAND_LONG,
                                PARAM_*)
``qdd/D/ack``                   appliance -> operator replies (COMMAND_ACK,
                                PARAM_VALUE)
``qdd/D/presence``              the appliance's liveliness token
``qdd/D/state``                 queryable: the current state, setpoint, limits, last
                                fault and parameter table (JSON)
``qdd/D/eventlog``              queryable: the logged QDD_EVENTs (``?since=N``: those
                                after seq N), for a monitor that was away
``qdd/D/arm/centring``          appliance -> arm: travel centring requests as JSON,
                                for arm controllers that do not speak MAVLink
``qdd/operator/<name>/presence``  an operator's liveliness token
==============================  ===============================================

Every name is one key-expression chunk: ``[A-Za-z0-9_-]+``. ``operator`` is
reserved (it is the operators' subtree), so it is not a valid device name.
Monitors subscribe to :func:`telemetry_monitor` (``qdd/*/telemetry/**``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..config.link import KEY_CHUNK, OPERATOR_SUBTREE
from ..config.link import validate_chunk as validate_chunk
from ..config.link import validate_device as validate_device

ROOT = "qdd"
MAVLINK_ENCODING = "application/x-mavlink2"
JSON_ENCODING = "application/json"

KeyKind = Literal["telemetry", "events", "cmd", "ack", "presence", "state", "eventlog", "arm"]

QueryName = Literal["state", "eventlog"]

_SINGLE: tuple[KeyKind, ...] = ("events", "cmd", "ack", "presence", "state", "eventlog")


@dataclass(frozen=True)
class DeviceKeys:
    """The keys of one device; build with :func:`device_keys`."""

    device: str

    def __post_init__(self) -> None:
        validate_device(self.device)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.device}"

    def telemetry(self, msg_name: str) -> str:
        """``qdd/D/telemetry/<msg_name>``; the name is a MAVLink message name."""
        validate_chunk(msg_name, key="link.message")
        return f"{self.prefix}/telemetry/{msg_name}"

    @property
    def telemetry_all(self) -> str:
        """All of this device's telemetry: ``qdd/D/telemetry/*``."""
        return f"{self.prefix}/telemetry/*"

    @property
    def events(self) -> str:
        return f"{self.prefix}/events"

    @property
    def cmd(self) -> str:
        return f"{self.prefix}/cmd"

    @property
    def ack(self) -> str:
        return f"{self.prefix}/ack"

    @property
    def presence(self) -> str:
        return f"{self.prefix}/presence"

    @property
    def arm_centring(self) -> str:
        """``qdd/D/arm/centring``: the travel centring requests, JSON (link/feed.py)."""
        return f"{self.prefix}/arm/centring"

    def query(self, name: QueryName) -> str:
        """``qdd/D/state`` or ``qdd/D/eventlog``: the appliance's queryables."""
        return f"{self.prefix}/{name}"


def device_keys(device: str) -> DeviceKeys:
    return DeviceKeys(device)


def operator_presence(name: str) -> str:
    """``qdd/operator/<name>/presence``: an operator's liveliness token."""
    validate_chunk(name, key="link.operator")
    return f"{ROOT}/{OPERATOR_SUBTREE}/{name}/presence"


def operators_presence() -> str:
    """Every operator's presence: ``qdd/operator/*/presence``."""
    return f"{ROOT}/{OPERATOR_SUBTREE}/*/presence"


def telemetry_monitor(device: str = "*") -> str:
    """Telemetry of one device, or of all (``qdd/*/telemetry/**``) for monitors."""
    if device != "*":
        validate_device(device)
    return f"{ROOT}/{device}/telemetry/**"


def key_kind(key: str) -> KeyKind | None:
    """Which part of the key space a concrete key is in; None if it is not ours."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT or parts[1] == OPERATOR_SUBTREE:
        return None
    if not KEY_CHUNK.fullmatch(parts[1]):
        return None
    if len(parts) == 4 and parts[2] == "telemetry" and KEY_CHUNK.fullmatch(parts[3]):
        return "telemetry"
    if len(parts) == 4 and parts[2] == "arm" and parts[3] == "centring":
        return "arm"
    if len(parts) == 3:
        for kind in _SINGLE:
            if parts[2] == kind:
                return kind
    return None
