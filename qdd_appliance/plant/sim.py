"""The virtual plant on a python-can bus: firmware emulator + physics + FT300 model.

Lockstep: call :meth:`VirtualPlant.advance_to` with simulated time (a
:class:`~qdd_appliance.clock.LockstepClock` hook does it); frames the host sent
since the last advance are taken as arriving at the previous advance time.
Real time: :class:`RealtimePlantThread` runs the same object beside the appliance.
"""

from __future__ import annotations

import heapq
import itertools
import random
import threading
import time

import can

from ..errors import BusError
from ..hardware.bus import FrameBus, recv_frame, recv_frame_nowait, send_frame_nowait
from ..protocol import CanFrame
from ..protocol.profiles import FirmwareProfile
from .centringarm import CentringArm
from .disturbance import Disturbance
from .faults import FaultHooks
from .firmware import FirmwareEmulator
from .ft300 import Ft300Model
from .params import PlantParams
from .physics import Physics, PlantState


class VirtualPlant:
    def __init__(
        self,
        bus: can.BusABC,
        profile: FirmwareProfile,
        *,
        motor_id: int | None = None,
        params: PlantParams | None = None,
        disturbance: Disturbance | None = None,
        seed: int = 0,
        faults: FaultHooks | None = None,
    ) -> None:
        self.bus = bus
        self._frames = bus if isinstance(bus, FrameBus) else None  # no Messages, if it can
        self.profile = profile
        self.params = params or PlantParams()
        self.faults = faults or FaultHooks()
        self.rng = random.Random(seed)
        self.physics = Physics(self.params, disturbance)
        mid = profile.motor.default_motor_id if motor_id is None else motor_id
        self.firmware = FirmwareEmulator(profile, mid, self.params, self.faults, self.rng)
        self.ft300 = Ft300Model(self.params, self.faults, self.rng)
        self._now = 0.0
        self._outbox: list[tuple[float, int, CanFrame]] = []
        self._seq = itertools.count()
        self._period = 1.0 / profile.status.periodic_hz
        self._next_periodic = self._period
        self._current_ref = self.firmware.current_ref
        #: the arm that honours centring requests (None: the base is held still)
        self.arm: CentringArm | None = None

    @property
    def state(self) -> PlantState:
        """The true state (for tests and benchmarks only: the appliance never reads it)."""
        return self.physics.state

    @property
    def now(self) -> float:
        return self._now

    # --- time -----------------------------------------------------------------------

    def advance_to(self, t: float, inbound: list[tuple[CanFrame, float]] | None = None) -> None:
        """Bring the plant to time ``t``. Without ``inbound``, frames waiting on the bus
        are taken as having arrived at the previous advance time."""
        if inbound is None:
            inbound = []
            while (got := recv_frame_nowait(self.bus, self._frames)) is not None:
                inbound.append((got[0], self._now))
        for frame, arrival in inbound:
            self._integrate_to(max(arrival, self._now) + self.params.command_latency_s)
            replies = self.firmware.on_frame(frame, self.state.t, self.state)
            if replies and self.profile.status.mode == "query-reply":
                self._queue_reply()
        self._integrate_to(t)
        self._flush(t)
        self._now = max(self._now, t)

    def _integrate_to(self, t: float) -> None:
        phys = self.physics
        s = phys.state
        h = self.params.substep_s
        if s.t + h > t + 1e-12:  # not a substep to take (run_until's own test)
            self.ft300.release(s.t)
            return
        arm = self.arm
        if arm is not None:  # the base's offset, held over this run of the fast loop
            arm.advance(s.t)
            phys.base_offset_m, phys.base_speed_m_s = arm.offset_m, arm.speed_m_s
        heat = self.faults.board_heat_c_per_s * h
        m_probe = self.params.probe_mass_kg
        ft = self.ft300
        periodic = self.profile.status.mode == "periodic"
        # the fast loop runs up to the next event (an FT300 sample, a periodic status)
        while phys.run_until(t, min(ft.next_sample_t, self._next_periodic) if periodic
                             else ft.next_sample_t, self._current_ref, ft, heat,
                             self.firmware):
            if ft.sample_due(s.t):
                ft.take(s.t, s.contact_n, m_probe * s.accel)
            if periodic and s.t >= self._next_periodic:
                self._next_periodic += self._period
                self._queue_reply()
        ft.release(s.t)

    def _queue_reply(self) -> None:
        f = self.faults
        if f.silent:
            return
        frame = self.firmware.reply_frame(self.state)
        if f.drop_tx_fraction and self.rng.random() < f.drop_tx_fraction:
            self.firmware.counters.tx_dropped += 1
            return
        due = self.state.t + self.params.reply_latency_s + f.reply_delay_s
        heapq.heappush(self._outbox, (due, next(self._seq), frame))

    def _flush(self, t: float) -> None:
        while self._outbox and self._outbox[0][0] <= t + 1e-12:
            _, _, frame = heapq.heappop(self._outbox)
            send_frame_nowait(self.bus, self._frames, frame)
            self.firmware.counters.tx += 1

    def next_event(self) -> float:
        """The earliest time the plant has something to send."""
        return self._outbox[0][0] if self._outbox else float("inf")


class RealtimePlantThread:
    """Runs a :class:`VirtualPlant` against the monotonic clock in a daemon thread."""

    def __init__(self, plant: VirtualPlant, *, step_s: float = 1e-3) -> None:
        self.plant = plant
        self.step_s = step_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="virtual-plant", daemon=True)
        self._t0 = 0.0
        self.error: BaseException | None = None
        self.lock = threading.Lock()  # held while the plant state changes

    def start(self) -> None:
        self._t0 = time.monotonic() - self.plant.now
        self.plant.ft300.time_offset = self._t0  # FT300 stamps on the host's monotonic clock
        self._thread.start()

    @property
    def native_id(self) -> int | None:
        """The plant thread's id for the OS (None before :meth:`start`): for its
        scheduling policy."""
        return self._thread.native_id

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> RealtimePlantThread:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _plant_time(self) -> float:
        return time.monotonic() - self._t0

    def _run(self) -> None:
        plant = self.plant
        next_step = plant.now + self.step_s
        try:
            while not self._stop.is_set():
                now = self._plant_time()
                wake = min(next_step, plant.next_event())
                got = recv_frame(plant.bus, max(0.0, wake - now))
                now = self._plant_time()
                with self.lock:
                    inbound = [(got[0], now)] if got is not None else []
                    while (more := recv_frame(plant.bus, 0.0)) is not None:
                        inbound.append((more[0], now))
                    plant.advance_to(now, inbound)
                if now >= next_step:
                    next_step += self.step_s
                    if next_step < now:
                        next_step = now + self.step_s
        except BusError as exc:
            if not self._stop.is_set():
                self.error = exc
