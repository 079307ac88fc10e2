"""The virtual plant in its own process, as the motor is its own device on the Pi.

:class:`PlantProcess` starts a child interpreter (``subprocess``, in its own session,
so the appliance's process shares no GIL with the plant and a Ctrl-C at the terminal
reaches only the parent) that builds the :class:`~.sim.VirtualPlant` from the
configuration and steps it against ``time.monotonic`` like
:class:`~.sim.RealtimePlantThread`. The parent keeps the other ends:
:attr:`PlantProcess.bus`, an :class:`~.ipcbus.IpcBus` to drive the motor on, and
:attr:`PlantProcess.force`, the FT300 samples (:mod:`.ipcforce`), and
:attr:`PlantProcess.arm_requests`, the travel centring's requests to the simulated arm
(:mod:`.ipcarm`; the child hangs the arm on its plant when ``[centring]`` is enabled, as
the lockstep rig does, and hands it each request as it arrives).

Parent and child talk through inherited file descriptors only: the three socket pairs,
and a pipe each way for pickles (the configuration in; "ready" and, at the end, a
:class:`PlantReport` out). The child stops when the parent closes its end of the bus
(or dies: the kernel closes it). :meth:`PlantProcess.stop` closes, waits, and kills
the child if it has not gone: whatever happens, no child is left behind.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ..config.app import AppConfig
from ..errors import BusError
from ..hardware.bus import recv_frame
from ..protocol import CanFrame
from ..protocol.profiles import FirmwareProfile
from .centringarm import CentringArm
from .ipcarm import ArmRequestReceiver, ArmRequestSender
from .ipcbus import IpcBus, socket_pair
from .ipcforce import ForceSender, IpcForceSource
from .sim import VirtualPlant
from .simulation import make_plant

#: a fresh interpreter imports numpy, scipy and the plant: allow for a loaded machine
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 2.0
READY = "ready"
_CHILD = "from qdd_appliance.plant.process import child_main; child_main()"
_PACKAGE_ROOT = str(Path(__file__).resolve().parents[2])


@dataclass(frozen=True, slots=True)
class PlantReport:
    """What the plant saw, sent by the child as it exits."""

    frames_received: int  # on the bus, every id
    frames_sent: int
    rx_valid: int  # commands the firmware accepted
    tx: int  # statuses the firmware sent
    last_received: CanFrame | None  # the last frame the plant took off the bus
    ft_samples_sent: int
    ft_samples_dropped: int
    plant_time_s: float
    error: str = ""  # empty: it stopped because the parent closed the bus
    arm_requests: int = 0  # centring requests the arm was handed
    arm_offset_m: float = 0.0  # where the arm left the base (+ toward the tissue)


class PlantProcess:
    """The virtual plant in a child process; see the module doc. A context manager."""

    def __init__(self, cfg: AppConfig, profile: FirmwareProfile, *, step_s: float = 1e-3,
                 start_timeout_s: float = START_TIMEOUT_S) -> None:
        self._setup = (cfg, profile, step_s)
        self._start_timeout_s = start_timeout_s
        host_can, self._plant_can = socket_pair()
        host_force, self._plant_force = socket_pair()
        host_arm, self._plant_arm = socket_pair()
        self.bus = IpcBus(host_can, channel="plant-process")
        self.force = IpcForceSource(host_force)
        self.arm_requests = ArmRequestSender(host_arm)
        self._proc: subprocess.Popen[bytes] | None = None
        self._reports: IO[bytes] | None = None
        self.report: PlantReport | None = None
        self._stopped = False

    @property
    def exitcode(self) -> int | None:
        return None if self._proc is None else self._proc.returncode

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def start(self) -> None:
        """Start the child and wait until its plant runs; BusError if it does not."""
        reports_r, reports_w = os.pipe()
        self._reports = os.fdopen(reports_r, "rb")
        fds = (self._plant_can.fileno(), self._plant_force.fileno(),
               self._plant_arm.fileno(), reports_w)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (_PACKAGE_ROOT, env.get("PYTHONPATH"))
                                            if p)
        env.setdefault("OPENBLAS_NUM_THREADS", "1")  # BLAS helper threads only wait here
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, *map(str, fds)], stdin=subprocess.PIPE,
                pass_fds=fds, start_new_session=True, env=env)
        except OSError as exc:
            self.stop()
            raise BusError(f"cannot start the plant process: {exc}") from exc
        finally:  # the child holds its own copies now (or never will)
            self._close_plant_ends()
            os.close(reports_w)
        try:  # a Ctrl-C while the child starts must not leave it behind
            assert self._proc.stdin is not None
            with contextlib.suppress(OSError), self._proc.stdin as setup:  # died: see below
                pickle.dump(self._setup, setup)
            ready = self._receive(self._start_timeout_s)
        except BaseException:
            self.stop()
            raise
        if ready != READY:
            self.stop()
            raise BusError(f"the plant process did not start within "
                           f"{self._start_timeout_s:g} s (exit code {self.exitcode})")

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> PlantReport | None:
        """Close the bus (the child's cue to stop), collect its report, reap it."""
        if self._stopped:
            return self.report
        self._stopped = True
        self.bus.shutdown()
        proc = self._proc
        if proc is not None:
            got = self._receive(timeout_s) if proc.returncode is None else None
            self.report = got if isinstance(got, PlantReport) else None
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._reports is not None:
            self._reports.close()
        self.force.close()
        self.arm_requests.close()
        self._close_plant_ends()
        return self.report

    def _close_plant_ends(self) -> None:
        for end in (self._plant_can, self._plant_force, self._plant_arm):
            end.close()

    def _receive(self, timeout_s: float) -> Any:
        """The child's next pickle, or None if none comes within ``timeout_s``."""
        if self._reports is None or not select.select([self._reports], [], [], timeout_s)[0]:
            return None
        try:
            return pickle.load(self._reports)
        except (EOFError, OSError, pickle.UnpicklingError):
            return None

    def __enter__(self) -> PlantProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- the child ---------------------------------------------------------------------


def child_main() -> None:
    """The child's entry (``python -c``): argv holds the bus, force, arm and report fds;
    the setup pickle comes on stdin."""
    can_fd, force_fd, arm_fd, report_fd = (int(a) for a in sys.argv[1:5])
    cfg, profile, step_s = pickle.load(sys.stdin.buffer)
    from . import fastkernel  # noqa: F401 (the compiled fast loop: numba loads before the plant runs)
    bus = IpcBus(socket.socket(fileno=can_fd), channel="plant-process")
    force = ForceSender(socket.socket(fileno=force_fd))
    arm = ArmRequestReceiver(socket.socket(fileno=arm_fd))
    with os.fdopen(report_fd, "wb") as reports:
        try:
            plant = make_plant(cfg, bus, profile)
            if cfg.centring.enabled:  # the arm that honours the requests, as in lockstep
                plant.arm = CentringArm()
            stepper = _Stepper(plant, bus, force, step_s,
                               arm if plant.arm is not None else None)
            _send(reports, READY)
            error = ""
            try:
                stepper.run()
            except BaseException as exc:
                error = f"{type(exc).__name__}: {exc}"
                raise
            finally:
                _send(reports, stepper.report(error))
        finally:
            bus.shutdown()
            force.close()
            arm.close()


def _send(reports: IO[bytes], obj: object) -> None:
    with contextlib.suppress(OSError):  # the parent is gone
        pickle.dump(obj, reports)
        reports.flush()


class _Stepper:
    """The child's loop: :class:`~.sim.RealtimePlantThread`'s, on the IPC ends."""

    def __init__(self, plant: VirtualPlant, bus: IpcBus, force: ForceSender,
                 step_s: float, arm: ArmRequestReceiver | None = None) -> None:
        self.plant, self.bus, self.force, self.step_s = plant, bus, force, step_s
        self.arm = arm
        self.arm_requests = 0
        self.last: CanFrame | None = None
        self._t0 = time.monotonic() - plant.now
        plant.ft300.time_offset = self._t0  # FT300 stamps on the host's monotonic clock

    def run(self) -> None:
        """Until the parent closes the bus (BusError for any other bus failure)."""
        plant = self.plant
        next_step = plant.now + self.step_s
        try:
            while True:
                now = time.monotonic() - self._t0
                frames, open_ = self._receive(max(0.0, min(next_step, plant.next_event()) - now))
                now = time.monotonic() - self._t0
                if frames:
                    self.last = frames[-1]
                self.take_arm_requests()
                plant.advance_to(now, [(f, now) for f in frames])
                self.force.send(plant.ft300.poll())
                if not open_:
                    return
                if now >= next_step:
                    next_step += self.step_s
                    if next_step < now:  # fell behind: resynchronise
                        next_step = now + self.step_s
        except BusError:
            if not self.bus.peer_closed:
                raise

    def take_arm_requests(self) -> None:
        """Hand the arm the centring requests that came, stamped with the plant's time
        (it acts its ``delay_s`` after); nothing to read with no arm hung (centring off)."""
        arm = self.plant.arm
        if self.arm is None or arm is None:
            return
        for r in self.arm.poll():
            arm.request(self.plant.now, r.seq, r.distance_m, r.urgency)
            self.arm_requests += 1

    def _receive(self, timeout: float) -> tuple[list[CanFrame], bool]:
        """The frames waiting (the first waited for up to ``timeout``), and whether the
        bus is still open: frames that arrived before the parent closed are kept."""
        frames: list[CanFrame] = []
        wait = timeout
        try:
            while (got := recv_frame(self.bus, wait)) is not None:
                frames.append(got[0])
                wait = 0.0
        except BusError:
            if not self.bus.peer_closed:
                raise
            return frames, False
        return frames, True

    def report(self, error: str) -> PlantReport:
        c = self.plant.firmware.counters
        return PlantReport(
            frames_received=self.bus.frames_received, frames_sent=self.bus.frames_sent,
            rx_valid=c.rx_valid, tx=c.tx, last_received=self.last,
            ft_samples_sent=self.force.sent, ft_samples_dropped=self.force.dropped,
            plant_time_s=self.plant.now, error=error, arm_requests=self.arm_requests,
            arm_offset_m=0.0 if self.plant.arm is None else self.plant.arm.offset_m)


__all__ = ["PlantProcess", "PlantReport"]
