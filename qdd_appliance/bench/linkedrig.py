"""The rig of the link rows (bench/linkrows.py): the appliance on the virtual plant in
lockstep, paced to real time on its own thread (zenoh's threads and the link service's
get the CPU, and link loss is decided in wall time), its
:class:`~..link.service.LinkService` listening on a free loopback port with a signing
key and a replay state file, and an operator station with that key."""


from __future__ import annotations

import contextlib
import socket
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..app.rig import configured_rig
from ..appliance.core import Appliance
from ..config.app import AppConfig
from ..config.link import LinkServiceConfig, SigningConfig
from ..link import keys
from ..link.service import LinkService
from ..link.session import LinkConfig
from ..link.station.operator import Operator
from ..plant.sim import VirtualPlant
from ..protocol.profiles import FirmwareProfile
from ..safety.states import State

KEY = bytes(range(32))  # the rig's signing key (a fixed test key)
WAIT_S = 10.0  # wall seconds for a state or an answer
SETTLE_S = 0.4  # wall seconds for a payload to have been handled
SURFACE_M = 0.010
TARGET_N = 5.0
SPEED = 1.0  # simulated seconds per wall second


def free_port() -> int:
    """A loopback TCP port that was free a moment ago (for a zenoh listen endpoint)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LinkRig:
    app: Appliance
    plant: VirtualPlant
    service: LinkService
    op: Operator | None
    endpoint: str
    device: str
    link: LinkConfig = field(default_factory=LinkConfig)
    service_cfg: LinkServiceConfig = field(default_factory=LinkServiceConfig)
    hot: list[int] = field(default_factory=lambda: [0])  # non-zero sent in FAULT/STANDBY
    peak: list[float] = field(default_factory=lambda: [0.0])
    errors: list[BaseException] = field(default_factory=list)

    @property
    def operator(self) -> Operator:
        assert self.op is not None, "no operator on the rig"
        return self.op

    def join(self) -> None:
        """The rig's operator, signing with the key, beating for the device."""
        self.op = Operator(LinkConfig(connect=(self.endpoint,)), name="rows",
                           signing=SigningConfig(KEY, link_id=3))
        self.op.attach(self.device)

    def restart_service(self) -> None:
        """The link service stops (the operator leaves with it) and a new one starts for
        the same device, with the same replay state file; the operator joins again."""
        self.operator.close()
        self.op = None
        self.service.close()
        self.service = LinkService(self.link, self.service_cfg)
        self.service.attach(self.app)
        self.join()

    def wait(self, pred: Callable[[], bool], timeout: float = WAIT_S) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            time.sleep(0.01)  # polling a state another thread changes (wall time)
        return pred()

    def put(self, payload: bytes) -> None:
        self.operator.session.put(keys.device_keys(self.device).cmd, payload)


def _paced(app: Appliance, rig: LinkRig, stop: threading.Event) -> threading.Thread:
    t0 = time.monotonic()

    def on_tick(t: float) -> None:
        rig.service.on_tick(t)
        if app.state in (State.FAULT, State.STANDBY) and app.sent_a:
            rig.hot[0] += 1
        rig.peak[0] = max(rig.peak[0], rig.plant.state.contact_n)
        ahead = t / SPEED - (time.monotonic() - t0)
        if ahead > 0.002:
            time.sleep(ahead)  # pacing the lockstep loop to the wall

    def target() -> None:
        try:
            app.run(stop, on_tick=on_tick)
        except BaseException as exc:
            rig.errors.append(exc)

    thread = threading.Thread(target=target, name="linkrows-loop", daemon=True)
    thread.start()
    return thread


@contextlib.contextmanager
def link_rig(cfg: AppConfig, profile: FirmwareProfile) -> Iterator[LinkRig]:
    cfg = replace(cfg, control=replace(cfg.control, auto_arm=False, force_n=TARGET_N),
                  sim=replace(cfg.sim, enabled=True,
                              params=replace(cfg.sim.params, surface_m=SURFACE_M)))
    sim = configured_rig(cfg, profile, motion="none", seed=1, prefix="linkrows")
    app = sim.appliance(cfg)
    app.exit_on_fault = False
    device, endpoint = f"rows{uuid.uuid4().hex[:8]}", f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    thread: threading.Thread | None = None
    with tempfile.TemporaryDirectory(prefix="qdd-linkrows-") as tmp:
        link = LinkConfig(device=device, listen=(endpoint,))
        svc_cfg = LinkServiceConfig(signing_key=KEY.hex(), status_rate_hz=4.0,
                                    replay_state_path=str(Path(tmp) / "replay.json"))
        rig = LinkRig(app, sim.plant, LinkService(link, svc_cfg), None, endpoint, device,
                      link=link, service_cfg=svc_cfg)
        try:
            rig.service.attach(app)
            rig.join()
            thread = _paced(app, rig, stop)
            yield rig
        finally:
            stop.set()
            if thread is not None:
                thread.join(WAIT_S)
            if rig.op is not None:
                rig.op.close()
            rig.service.close()
            sim.close()


__all__ = ["KEY", "SETTLE_S", "TARGET_N", "WAIT_S", "LinkRig", "free_port", "link_rig"]
