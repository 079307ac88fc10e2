"""The real appliance side of the link for end-to-end tests: an Appliance on the virtual
plant (:func:`make_appliance`), run on a thread (:func:`run_paced`), and with a
LinkService listening on a free loopback port (:func:`linked_appliance`), signed and
with the real operator attached (:func:`operated_appliance`).

The appliance runs in lockstep, paced to ``SPEED`` simulated seconds per wall second,
so zenoh's threads and the service thread get the CPU and nothing depends on this
machine keeping a real-time 1 kHz loop. Auto-arm is off, the tissue surface is 10 mm
away and still.
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import can

from qdd_appliance.app.rig import lockstep_rig
from qdd_appliance.appliance.core import Appliance
from qdd_appliance.clock import LockstepClock
from qdd_appliance.config.app import load_config
from qdd_appliance.link.frames import SigningConfig
from qdd_appliance.link.service import LinkService, LinkServiceConfig
from qdd_appliance.link.session import LinkConfig, Profile
from qdd_appliance.link.station.operator import Operator
from qdd_appliance.plant.simulation import make_plant
from qdd_appliance.protocol.profiles import load_profile

from .delayproxy import free_port

SPEED = 2.0  # simulated seconds per wall second
WAIT_S = 10.0


@dataclass
class Running:
    app: Appliance
    stop: threading.Event
    thread: threading.Thread
    buses: list[can.BusABC]
    error: list[BaseException] = field(default_factory=list)

    def end(self) -> None:
        self.stop.set()
        self.thread.join(10.0)
        for bus in self.buses:
            bus.shutdown()
        assert not self.thread.is_alive() and not self.error, self.error


def make_appliance() -> tuple[Appliance, LockstepClock, list[can.BusABC]]:
    cfg = load_config("configs/sim.toml", env={})
    cfg = replace(cfg, bus=replace(cfg.bus, channel=f"link-{uuid.uuid4().hex}"),
                  control=replace(cfg.control, auto_arm=False),
                  sim=replace(cfg.sim, motion="none",
                              params=replace(cfg.sim.params, surface_m=0.010)))
    prof = load_profile(cfg.motor.profile)
    rig = lockstep_rig(prof, cfg.motor.motor_id, lambda bus: make_plant(cfg, bus, prof),
                       bus=cfg.bus)
    app = Appliance(cfg, rig.motor, rig.plant.ft300, rig.clock)
    app.exit_on_fault = False  # a linked appliance waits in FAULT for a reset
    return app, rig.clock, [rig.host_bus, rig.plant_bus]


def run_paced(app: Appliance, buses: list[can.BusABC],
              on_tick: Callable[[float], None]) -> Running:
    stop = threading.Event()
    t0 = time.monotonic()

    def tick(t: float) -> None:
        on_tick(t)
        ahead = t / SPEED - (time.monotonic() - t0)
        if ahead > 0.002:
            time.sleep(ahead)  # not a wait: the pacing, SPEED simulated s per wall s

    running = Running(app, stop, threading.Thread(target=lambda: None), buses)

    def target() -> None:
        try:
            app.run(stop, on_tick=tick)
        except BaseException as exc:
            running.error.append(exc)

    running.thread = threading.Thread(target=target, name="test-loop", daemon=True)
    running.thread.start()
    return running


@dataclass
class LinkedAppliance:
    endpoint: str  # the service's zenoh listener
    device: str
    app: Appliance
    service: LinkService


@contextlib.contextmanager
def linked_appliance(*, signing_key: bytes | None = None, status_rate_hz: float = 4.0,
                     profile: Profile = "normal", high_latency_period_s: float = 10.0,
                     wall: Callable[[], float] = time.time,
                     monotonic: Callable[[], float] = time.monotonic,
                     link: LinkConfig | None = None, system_id: int = 1,
                     ) -> Iterator[LinkedAppliance]:
    """The service's ``wall`` and ``monotonic`` clocks may be a scaled (simulated) time;
    the appliance's loop keeps its own paced lockstep time. With ``link`` (a device
    behind a router, say) the service uses it instead of a listener of its own, and
    ``endpoint`` is its first connect (or listen) endpoint."""
    app, _clock, buses = make_appliance()
    if link is None:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        link = LinkConfig(device=f"rig{uuid.uuid4().hex[:8]}", listen=(endpoint,),
                          profile=profile)
    else:
        endpoint = (link.connect or link.listen)[0]
    device = link.device
    service = LinkService(
        link,
        LinkServiceConfig(signing_key=None if signing_key is None else signing_key.hex(),
                          status_rate_hz=status_rate_hz, system_id=system_id,
                          high_latency_period_s=high_latency_period_s),
        wall=wall, monotonic=monotonic)
    running: Running | None = None
    try:
        service.attach(app)
        running = run_paced(app, buses, service.on_tick)
        yield LinkedAppliance(endpoint, device, app, service)
    finally:
        if running is not None:
            running.stop.set()
            running.thread.join(10.0)
        service.close()
        for bus in buses:
            bus.shutdown()


@dataclass
class OperatedAppliance:
    endpoint: str
    device: str
    app: Appliance
    service: LinkService
    op: Operator


@contextlib.contextmanager
def operated_appliance(key: bytes, *, name: str, link_id: int
                       ) -> Iterator[OperatedAppliance]:
    """A signed :func:`linked_appliance` and a real Operator (signing with ``key`` on
    ``link_id``) attached to it."""
    with linked_appliance(signing_key=key) as la:
        op = Operator(LinkConfig(connect=(la.endpoint,)), name=name,
                      signing=SigningConfig(key, link_id=link_id))
        op.attach(la.device)
        try:
            yield OperatedAppliance(la.endpoint, la.device, la.app, la.service, op)
        finally:
            op.close()
