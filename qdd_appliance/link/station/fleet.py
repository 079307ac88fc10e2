"""Several appliances on one console: :func:`survey`, what ``qdd fleet`` lists.

Behind one zenoh router (or any session that reaches them), every appliance is a
device name of its own (``link.device``, its own key prefix ``qdd/<dev>/``) and a
MAVLink system id of its own. The survey, from one operator session:

- presence: a liveliness query on ``qdd/*/presence`` (the appliances' tokens);
- state, force and setpoint: a :class:`~.monitor.Monitor` over every device, until each
  present one has shown a HEARTBEAT and a probe state (or ``wait_s`` runs out);
- link health: each device's ``qdd/<dev>/state`` query (link_ok, operators), and the
  query's round trip.

A device that is present but silent is listed with ``complete`` false; one that sends
telemetry without a presence token is listed with ``present`` false.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import zenoh

from .. import keys
from .monitor import Monitor
from .view import Views

PRESENCE_TIMEOUT_S = 2.0


def present_devices(session: zenoh.Session, timeout_s: float = PRESENCE_TIMEOUT_S
                    ) -> set[str]:
    """The device names whose presence token is alive now."""
    out = set()
    for reply in session.liveliness().get(f"{keys.ROOT}/*/presence", timeout=timeout_s):
        if reply.ok is not None and keys.key_kind(str(reply.ok.key_expr)) == "presence":
            out.add(str(reply.ok.key_expr).split("/")[1])
    return out


def _state_of(session: zenoh.Session, device: str, timeout_s: float,
              monotonic: Callable[[], float]) -> dict[str, Any]:
    asked = monotonic()
    for reply in session.get(keys.device_keys(device).query("state"), timeout=timeout_s):
        if reply.ok is not None:
            doc = json.loads(reply.ok.payload.to_string())
            if isinstance(doc, dict):
                return {"link_ok": doc.get("link_ok"), "operators": doc.get("operators"),
                        "query_ms": round((monotonic() - asked) * 1000.0, 2)}
    return {"link_ok": None, "operators": None, "query_ms": None}


def survey(session: zenoh.Session, mon: Monitor, *, wait_s: float,
           monotonic: Callable[[], float] = time.monotonic) -> list[dict[str, Any]]:
    """One entry per device seen (present or sending), sorted by name."""
    present = present_devices(session)
    views = Views()
    deadline = monotonic() + wait_s
    while (rest := deadline - monotonic()) > 0:
        if present and all(d in views.devices and views.devices[d].complete
                           for d in present):
            break
        r = mon.get(min(0.1, rest))
        if r is not None:
            views.update(r)
    now = monotonic()
    out = []
    for device in sorted(present | set(views.devices)):
        view = views.devices.get(device)
        entry: dict[str, Any] = {"device": device, "present": device in present,
                                 "complete": bool(view and view.complete)}
        if view is not None:
            doc = view.as_json(now)
            entry |= {k: doc[k] for k in ("state", "armed", "force_n", "setpoint_n",
                                          "faults", "age_s")}
        entry |= _state_of(session, device, PRESENCE_TIMEOUT_S, monotonic)
        out.append(entry)
    return out


__all__ = ["present_devices", "survey"]
