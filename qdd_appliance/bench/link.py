"""``qdd bench link``: the remote link on loopback: telemetry latency and drops, command
round trip.

Every measurement uses two real zenoh sessions in this process on 127.0.0.1 (one
listens on a free port, the other connects; multicast scouting off), so both ends
read one monotonic clock.

- Telemetry, at each rate (100 and 1000 Hz): a publisher thread offers
  QDD_PROBE_STATE frames on absolute deadlines through the appliance's own
  :class:`~qdd_appliance.link.outbox.Outbox` (best effort, drop-on-full), each
  stamped with its send time (``time_boot_us``) and numbered (``missed_deadlines``
  carries the sample number); an operator's
  :class:`~qdd_appliance.link.station.monitor.Monitor` receives. Latency is receive time
  minus send time; drops are frames offered and never received (the outbox's own
  refusals are reported apart).
- Command round trip: :meth:`Operator.send_command` (``set-force``, accepted in any
  state, alternating 5.0 / 5.5 N) against the real
  :class:`~qdd_appliance.link.service.LinkService` attached to an
  :class:`~qdd_appliance.appliance.core.Appliance` running its real-time loop on the
  virtual plant, so each round trip includes the wait for the next control tick
  (the loop executes commands) and the service thread's 10 ms cycle at worst. The
  loop's missed deadlines during that run are reported too.
- A fleet (issue 16): ``FLEET`` appliances' sessions (zenoh clients, each its own device
  and Outbox) publish QDD_PROBE_STATE at 100 Hz each through one router session (mode
  ``router``), and one monitor behind the router receives them all.
- The same round trip under a flood (issue 15): meanwhile another session puts a
  1 MB payload of back-to-back heartbeats on the device's ``cmd`` key every 50 ms,
  which the service drops unread (``oversized``, reported).

Wall-clock numbers: a benchmark, never a test.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
import uuid
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
import zenoh

from ..app.rig import appliance_on
from ..clock import MonotonicClock
from ..config.app import AppConfig
from ..hardware.bus import open_bus
from ..link import frames, keys
from ..link.dialect import qdd as mav2
from ..link.outbox import Outbox
from ..link.session import LinkConfig, open_session, undeclare
from ..link.station.operator import Operator
from ..plant.sim import RealtimePlantThread
from ..plant.simulation import make_plant
from ..protocol.profiles import FirmwareProfile
from .linkedrig import free_port

if TYPE_CHECKING:
    from ..link.service import LinkService

DEVICE = "bench"
SETTLE_S = 0.5  # after the last frame, wait this long for stragglers
WARMUP_S = 10.0


def _free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def _ms(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p99": None, "max": None}
    a = np.asarray(values) * 1e3
    return {"median": round(float(np.median(a)), 3),
            "p99": round(float(np.percentile(a, 99)), 3), "max": round(float(a.max()), 3)}


def _probe(n: int, sent_s: float) -> mav2.MAVLink_qdd_probe_state_message:
    return mav2.MAVLink_qdd_probe_state_message(
        frames.boot_us(sent_s), 5.0, 5.0, 0.1, math.nan, 40.0, 0.0, 0.01, 0.2, 0.2, 25.0,
        mav2.QDD_STATE_IN_CONTACT, 0, 1000.0, n)


def telemetry_latency(rate_hz: float, seconds: float) -> dict[str, Any]:
    """Latency and drops of QDD_PROBE_STATE at ``rate_hz`` for ``seconds``."""
    ep = _free_endpoint()
    key = keys.device_keys(DEVICE).telemetry("QDD_PROBE_STATE")
    codec = frames.MavCodec(1, 25)
    with open_session(LinkConfig(listen=(ep,))) as session:
        outbox = Outbox(session)
        outbox.start()
        with Operator(LinkConfig(connect=(ep,)), name="bench-monitor", passive=True) as op, \
                op.monitor([DEVICE], history=False) as mon:
            _warm_up(outbox, codec, key, mon)
            before = outbox.stats()
            sent: list[float] = []
            pub = threading.Thread(target=_publish, args=(outbox, codec, key, rate_hz,
                                                         seconds, sent), daemon=True)
            pub.start()
            latency: dict[int, float] = {}
            end = math.inf
            while time.monotonic() < end:
                if not pub.is_alive() and end == math.inf:
                    end = time.monotonic() + SETTLE_S
                r = mon.get(0.05)
                if r is not None and isinstance(r.msg, mav2.MAVLink_qdd_probe_state_message):
                    latency.setdefault(r.msg.missed_deadlines,
                                       r.t - r.msg.time_boot_us / 1e6)
            after = outbox.stats()
        outbox.stop()
    n = len(sent)
    got = [v for k, v in latency.items() if 0 <= k < n]
    return {"rate_hz": rate_hz, "seconds": seconds, "sent": n,
            "achieved_rate_hz": round(n / max(1e-9, sent[-1] - sent[0]), 1) if n > 1 else 0.0,
            "received": len(got), "dropped": n - len(got),
            "outbox_dropped": after.dropped - before.dropped,
            "latency_ms": _ms(got)}


FLEET = 3


def _router(ep: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", f'["{ep}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def fleet_latency(rate_hz: float, seconds: float, appliances: int = FLEET) -> dict[str, Any]:
    """Telemetry latency and drops of ``appliances`` devices at ``rate_hz`` each, all
    through one router to one monitor."""
    ep = _free_endpoint()
    devices = [f"{DEVICE}-{i}" for i in range(appliances)]
    with contextlib.ExitStack() as stack:
        stack.enter_context(_router(ep))
        outboxes = []
        for _ in devices:
            session = stack.enter_context(open_session(LinkConfig(mode="client",
                                                                  connect=(ep,))))
            outbox = Outbox(session)
            outbox.start()
            stack.callback(outbox.stop)
            outboxes.append(outbox)
        op = stack.enter_context(Operator(LinkConfig(mode="client", connect=(ep,)),
                                          name="bench-fleet", passive=True))
        mon = stack.enter_context(op.monitor(devices, history=False))
        keys_ = [keys.device_keys(d).telemetry("QDD_PROBE_STATE") for d in devices]
        for outbox, key in zip(outboxes, keys_, strict=True):
            _warm_up(outbox, frames.MavCodec(1, 25), key, mon)
        sent: list[list[float]] = [[] for _ in devices]
        pubs = [threading.Thread(target=_publish, args=(o, frames.MavCodec(1, 25), k, rate_hz,
                                                       seconds, sent[i]), daemon=True)
                for i, (o, k) in enumerate(zip(outboxes, keys_, strict=True))]
        for pub in pubs:
            pub.start()
        latency = _receive(mon, pubs)
    n = sum(len(s) for s in sent)
    got = [v for (dev, k), v in latency.items() if 0 <= k < len(sent[devices.index(dev)])]
    return {"appliances": appliances, "rate_hz": rate_hz, "seconds": seconds, "sent": n,
            "received": len(got), "dropped": n - len(got), "latency_ms": _ms(got)}


def _receive(mon: Any, pubs: list[threading.Thread]) -> dict[tuple[str, int], float]:
    latency: dict[tuple[str, int], float] = {}
    end = math.inf
    while time.monotonic() < end:
        if end == math.inf and not any(p.is_alive() for p in pubs):
            end = time.monotonic() + SETTLE_S
        r = mon.get(0.05)
        if r is not None and isinstance(r.msg, mav2.MAVLink_qdd_probe_state_message):
            latency.setdefault((r.device, r.msg.missed_deadlines),
                               r.t - r.msg.time_boot_us / 1e6)
    return latency


def _warm_up(outbox: Outbox, codec: frames.MavCodec, key: str, mon: Any) -> None:
    """Offer frames until one arrives: the publisher is declared and the route is up."""
    deadline = time.monotonic() + WARMUP_S
    while time.monotonic() < deadline:
        outbox.offer(key, codec.pack(_probe(1 << 31, time.monotonic())))
        r = mon.get(0.05)
        if r is not None:
            while mon.get(0.1) is not None:  # drain the warm-up frames
                pass
            return
    raise RuntimeError("no telemetry crossed loopback within 10 s")


def _publish(outbox: Outbox, codec: frames.MavCodec, key: str, rate_hz: float,
             seconds: float, sent: list[float]) -> None:
    period = 1.0 / rate_hz
    t0 = time.monotonic()
    for k in range(int(seconds * rate_hz)):
        wake = t0 + k * period
        if (ahead := wake - time.monotonic()) > 0:
            time.sleep(ahead)
        now = time.monotonic()
        outbox.offer(key, codec.pack(_probe(k, now)))
        sent.append(now)


FLOOD_BYTES = 1 << 20
FLOOD_PERIOD_S = 0.05


def _flood(ep: str, stop: threading.Event, started: threading.Event) -> threading.Thread:
    """An attacker's session: 1 MB of heartbeats on the cmd key every 50 ms until ``stop``
    (``started`` once the first went out)."""
    hb = frames.MavCodec(254, 1).pack(mav2.MAVLink_heartbeat_message(
        mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, mav2.MAV_STATE_ACTIVE, 3))
    payload = hb * (FLOOD_BYTES // len(hb))

    def run() -> None:
        with open_session(LinkConfig(connect=(ep,))) as s:
            pub = s.declare_publisher(keys.device_keys(DEVICE).cmd)
            while not stop.is_set():
                pub.put(payload)
                started.set()
                stop.wait(FLOOD_PERIOD_S)
            undeclare(pub)

    t = threading.Thread(target=run, name="bench-link-flood", daemon=True)
    t.start()
    return t


def command_round_trip(cfg: AppConfig, profile: FirmwareProfile, commands: int, *,
                       flood: bool = False) -> dict[str, Any]:
    """``commands`` set-force round trips against LinkService + Appliance in real time;
    with ``flood``, while another session floods the cmd key with 1 MB payloads."""
    from ..link.service import LinkService, LinkServiceConfig  # the appliance side

    cfg = replace(cfg, bus=replace(cfg.bus, channel=f"linkbench-{uuid.uuid4().hex}"),
                  control=replace(cfg.control, auto_arm=False))
    ep = _free_endpoint()
    host_bus, plant_bus = open_bus(cfg.bus), open_bus(cfg.bus)
    stop = threading.Event()
    rtts: list[float] = []
    results: dict[str, int] = {}
    attempts = 0
    oversized = 0
    flooding = threading.Event()
    try:
        clock = MonotonicClock()
        plant = make_plant(cfg, plant_bus, profile)
        app = appliance_on(cfg, profile, host_bus, clock, plant.ft300)
        app.exit_on_fault = False
        service = LinkService(LinkConfig(device=DEVICE, listen=(ep,)), LinkServiceConfig())
        service.attach(app)
        with RealtimePlantThread(plant):
            loop = threading.Thread(target=app.run, args=(stop,),
                                    kwargs={"on_tick": service.on_tick}, daemon=True)
            loop.start()
            with Operator(LinkConfig(connect=(ep,)), name="bench-operator") as op:
                op.attach(DEVICE)
                op.send_command(DEVICE, "set-force", 5.0, timeout=2.0)  # routes up
                flooder = _start_flood(ep, flooding, service) if flood else None
                attempts = _round_trips(op, commands, results, rtts)
                flooding.set()
                if flooder is not None:
                    flooder.join(5.0)
            stop.set()
            loop.join(5.0)
        oversized = service.stats().oversized
        service.close()
        stats = app.last_loop_stats
    finally:
        flooding.set()
        stop.set()
        host_bus.shutdown()
        plant_bus.shutdown()
    missed = None if stats is None else round(
        100.0 * stats.missed / max(1, stats.ticks + stats.missed), 4)
    return {"target": "LinkService + Appliance, real-time loop on the virtual plant"
                      + (", cmd key flooded with 1 MB payloads" if flood else ""),
            "commands": commands, "results": results, "attempts": attempts,
            "rtt_ms": _ms(rtts), "loop_missed_pct": missed, "oversized_dropped": oversized}


def _start_flood(ep: str, flooding: threading.Event, service: LinkService
                 ) -> threading.Thread:
    """The flooding session, once its payloads reach the service (or WARMUP_S passed)."""
    started = threading.Event()
    flooder = _flood(ep, flooding, started)
    started.wait(WARMUP_S)
    deadline = time.monotonic() + WARMUP_S
    while service.stats().oversized == 0 and time.monotonic() < deadline:
        time.sleep(0.01)  # polled: the service counts, it does not signal
    return flooder


def _round_trips(op: Operator, commands: int, results: dict[str, int],
                 rtts: list[float]) -> int:
    """``commands`` set-force commands, alternating 5 and 5.5 N; the sends they took."""
    attempts = 0
    for i in range(commands):
        res = op.send_command(DEVICE, "set-force", 5.0 + 0.5 * (i % 2), timeout=1.0, retries=3)
        results[res.outcome] = results.get(res.outcome, 0) + 1
        attempts += res.attempts
        if res.accepted:
            rtts.append(res.rtt_s)
    return attempts


def run_link_bench(cfg: AppConfig, profile: FirmwareProfile, *,
                   rates: tuple[float, ...] = (100.0, 1000.0), seconds: float = 5.0,
                   commands: int = 200) -> dict[str, Any]:
    return {"telemetry": [telemetry_latency(r, seconds) for r in rates],
            "fleet": fleet_latency(100.0, seconds),
            "command": command_round_trip(cfg, profile, commands),
            "command_flooded": command_round_trip(cfg, profile, commands, flood=True)}


def _cell(v: Any) -> str:
    return "-" if v is None else f"{v:g}" if isinstance(v, float) else str(v)


def _rows(head: tuple[str, ...], rows: list[tuple[Any, ...]]) -> list[str]:
    cells = [head, *[tuple(_cell(v) for v in r) for r in rows]]
    width = [max(len(r[i]) for r in cells) for i in range(len(head))]
    return ["  " + "  ".join(c.rjust(w) for c, w in zip(r, width, strict=True)) for r in cells]


def _results(results: Any) -> str:
    if isinstance(results, dict):
        return ", ".join(f"{k} {v}" for k, v in results.items())
    return str(results)


def table(result: dict[str, Any]) -> str:
    """``qdd bench link`` for people: one table for telemetry, one for commands."""
    lines = ["telemetry (QDD_PROBE_STATE over loopback zenoh); latency in ms"]
    lines += _rows(("rate Hz", "sent", "received", "dropped", "by outbox", "median", "p99",
                    "max"),
                   [(t["rate_hz"], t["sent"], t["received"], t["dropped"], t["outbox_dropped"],
                     t["latency_ms"]["median"], t["latency_ms"]["p99"], t["latency_ms"]["max"])
                    for t in result["telemetry"]])
    fleet = result.get("fleet")
    if fleet:
        lines.append(f"fleet: {fleet['appliances']} appliances behind one router, "
                     f"{fleet['rate_hz']:g} Hz each; latency in ms")
        lines += _rows(("sent", "received", "dropped", "median", "p99", "max"),
                       [(fleet["sent"], fleet["received"], fleet["dropped"],
                         fleet["latency_ms"]["median"], fleet["latency_ms"]["p99"],
                         fleet["latency_ms"]["max"])])
    commands = [c for c in (result.get("command"), result.get("command_flooded")) if c]
    if commands:
        lines.append("command round trips; time in ms")
        lines += _rows(("run", "commands", "sends", "median", "p99", "max", "loop missed %",
                        "oversized dropped"),
                       [("flooded" if "flooded" in c["target"] else "plain", c["commands"],
                         c["attempts"], c["rtt_ms"]["median"], c["rtt_ms"]["p99"],
                         c["rtt_ms"]["max"], c["loop_missed_pct"], c["oversized_dropped"])
                        for c in commands])
        for c in commands:
            lines.append(f"  {'flooded' if 'flooded' in c['target'] else 'plain'}: "
                         f"{c['target']}; results: {_results(c['results'])}")
    return "\n".join(lines)


__all__ = ["command_round_trip", "fleet_latency", "run_link_bench", "table",
           "telemetry_latency"]
