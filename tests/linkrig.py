"""The real appliance side of the link for end-to-end tests: an Appliance on the virtual
plant with a LinkService listening on a free loopback port.

The appliance runs in lockstep on a thread, paced to ``SPEED`` simulated seconds per
wall second (as in test_link_service), so nothing depends on this machine keeping a
real-time 1 kHz loop. Auto-arm is off, the tissue surface is 10 mm away and still.
"""

from __future__ import annotations

import contextlib
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, replace

from qdd_appliance.appliance import Appliance
from qdd_appliance.bus import open_bus
from qdd_appliance.clock import LockstepClock
from qdd_appliance.config import load_config
from qdd_appliance.driver import AkMotor
from qdd_appliance.link.service import LinkService, LinkServiceConfig
from qdd_appliance.link.session import LinkConfig, Profile
from qdd_appliance.profiles import load_profile
from qdd_appliance.simulation import make_plant

from .delayproxy import free_port

SPEED = 2.0  # simulated seconds per wall second
WAIT_S = 10.0


@dataclass
class LinkedAppliance:
    endpoint: str  # the service's zenoh listener
    device: str
    app: Appliance
    service: LinkService


@contextlib.contextmanager
def linked_appliance(*, signing_key: bytes | None = None, status_rate_hz: float = 4.0,
                     profile: Profile = "normal") -> Iterator[LinkedAppliance]:
    cfg = load_config("configs/sim.toml", env={})
    cfg = replace(cfg, bus=replace(cfg.bus, channel=f"rig-{uuid.uuid4().hex}"),
                  control=replace(cfg.control, auto_arm=False),
                  sim=replace(cfg.sim, motion="none",
                              params=replace(cfg.sim.params, surface_m=0.010)))
    prof = load_profile(cfg.motor.profile)
    clock = LockstepClock()
    plant_bus, host_bus = open_bus(cfg.bus), open_bus(cfg.bus)
    plant = make_plant(cfg, plant_bus, prof)
    clock.add_hook(plant.advance_to)
    app = Appliance(cfg, AkMotor(host_bus, prof, cfg.motor.motor_id, clock=clock.now),
                    plant.ft300, clock)
    app.exit_on_fault = False  # a linked appliance waits in FAULT for a reset
    device, endpoint = f"rig{uuid.uuid4().hex[:8]}", f"tcp/127.0.0.1:{free_port()}"
    service = LinkService(
        LinkConfig(device=device, listen=(endpoint,), profile=profile),
        LinkServiceConfig(signing_key=None if signing_key is None else signing_key.hex(),
                          status_rate_hz=status_rate_hz))
    stop = threading.Event()
    t0 = time.monotonic()

    def tick(t: float) -> None:
        service.on_tick(t)
        if (ahead := t / SPEED - (time.monotonic() - t0)) > 0.002:
            time.sleep(ahead)

    loop = threading.Thread(target=app.run, args=(stop,), kwargs={"on_tick": tick},
                            daemon=True, name="rig-loop")
    try:
        service.attach(app)
        loop.start()
        yield LinkedAppliance(endpoint, device, app, service)
    finally:
        stop.set()
        if loop.is_alive():
            loop.join(10.0)
        service.close()
        host_bus.shutdown()
        plant_bus.shutdown()
