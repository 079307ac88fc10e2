"""Fault rows with a real SIGKILL (issue 15): the appliance in its own process, killed
while it holds force, and the motor left to its own timeout or to ``qdd safe-stop``.

The plant runs here, in real time (:class:`~..plant.sim.RealtimePlantThread`), on a
python-can virtual channel. The appliance runs in a child interpreter
(:mod:`.killchild`) at 250 Hz (100 or 50 Hz where the host's control path does not fit
it), on an inter-process CAN bus (:mod:`~..plant.ipcbus`; the plant's bus has two ports,
that one and a node on the channel: :class:`TwoPort`), with the FT300's samples sent
over a second socket (:mod:`~..plant.ipcforce`). As the service runs under systemd, the
child's loop is SCHED_FIFO where the OS permits it, and the plant's thread, the FT300
feeder and the kill below it; the child's timing interlocks are at their bounds (a
loaded host delivers in bursts; none runs after the kill). Once the child says it has
held force settled (in contact for half a second, the estimate within 1 N of the
setpoint), it gets a real SIGKILL: no exit path of it runs. A child that trips first
(its stopping bound at a touch overshooting in real time) is no kill: a fresh plant and
child replace it, up to three. Then either nothing (the motor's own command timeout must
zero it) or, 20 ms later, ``qdd safe-stop``'s function from a fresh node on the channel
(systemd's ExecStopPost). The row measures, in wall time, how long the plant's motor
current takes to reach zero, and the true contact force's peak until then (the motor
holds the last command it was sent until its own timeout: without the safe stop, a
second of it).
"""

from __future__ import annotations

import contextlib
import math
import os
import pickle
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import IO

import can

from ..app.rtsched import PLANT_PRIORITY, realtime_for, realtime_priority, split_cpus
from ..config.app import AppConfig
from ..errors import QddError
from ..hardware.bus import BusConfig, open_bus
from ..hardware.safestop import safe_stop_confirmed
from ..plant.ipcbus import IpcBus, socket_pair
from ..plant.ipcforce import ForceSender
from ..plant.sim import RealtimePlantThread, VirtualPlant
from ..plant.simulation import make_plant
from ..protocol.profiles import FirmwareProfile
from ..safety.limits import FORCE_LIMIT_CEILING_N, SafetyConfig
from .faults import Result
from .killchild import SETTLED

NAMES = ("safe-stop-no-motor", "sigkill-real-then-safe-stop", "sigkill-real-no-safe-stop")
CONTACT_TIMEOUT_S = 60.0  # a fresh interpreter, numpy and the boot's timing, loaded
SURFACE_M = 0.008
KILL_RATE_HZ = 250.0
KILL_FALLBACK_HZ = (100.0, 50.0)  # a loaded host: its control path's p99 past 2 ms
KILL_APPROACH_M_S = 0.005
SAFE_STOP_AFTER_S = 0.020  # systemd notices the death and starts ExecStopPost
#: children tried for a row: one that trips before it holds force settled (a loaded host:
#: its stopping bound at a touch overshooting in real time) is no kill, and is replaced
KILL_ATTEMPTS = 3
_CHILD = "from qdd_appliance.bench.killchild import main; main()"
_ROOT = str(Path(__file__).resolve().parents[2])


def kill_config(cfg: AppConfig) -> AppConfig:
    c = replace(cfg.control, feedback="fused", rate_hz=KILL_RATE_HZ,
                fallback_rates_hz=KILL_FALLBACK_HZ, approach_speed_m_s=KILL_APPROACH_M_S,
                auto_arm=True, force_n=10.0)  # 10 N: ~0.7 A held, clear of friction
    link = replace(cfg.link, session=replace(cfg.link.session, enabled=False))
    return replace(cfg, control=c, link=link, safety=_relaxed(cfg.safety),
                   sim=replace(cfg.sim, enabled=True,
                               params=replace(cfg.sim.params, surface_m=SURFACE_M)))


def _relaxed(safety: SafetyConfig) -> SafetyConfig:
    """The child's timing interlocks at their bounds, as the tests' real-time runs have
    them (tests/realtime.py): a loaded host delivers statuses and FT300 samples in
    bursts, and what the rows prove is what happens after the kill, when none runs."""
    return replace(safety, status_timeout_periods=500, ft_dropout_s=1.0, deadline_burst=500)


class TwoPort(can.BusABC):
    """The plant's bus with two ports: the child's inter-process bus and a node on the
    virtual channel (where ``qdd safe-stop`` joins later). What the plant sends goes to
    both; it receives from either (polled: the plant waits at most a step)."""

    def __init__(self, ipc: IpcBus, node: can.BusABC) -> None:
        self.ipc, self.node = ipc, node
        self.channel_info = "two-port"
        super().__init__(channel="two-port")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with contextlib.suppress(can.CanError):  # the child gone: the other port still
            self.ipc.send(msg, timeout)
        self.node.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        end = time.monotonic() + (timeout or 0.0)
        while True:
            for port in (self.ipc, self.node):
                with contextlib.suppress(can.CanError):
                    msg = port.recv(0.0)
                    if msg is not None:
                        return msg, False
            if time.monotonic() >= end:
                return None, False
            time.sleep(0.0002)  # polling two ports (wall time)

    def shutdown(self) -> None:
        super().shutdown()


def _feed(plant: VirtualPlant, runner: RealtimePlantThread, out: ForceSender,
          stop: threading.Event) -> None:
    """The FT300's samples to the child, every 2 ms, until it is gone."""
    realtime_priority(PLANT_PRIORITY)  # the plant's side, below the child's loop
    while not stop.wait(0.002):
        with runner.lock:
            samples = plant.ft300.poll()
        try:
            out.send(samples)
        except (OSError, QddError):
            return


def _lines(stream: IO[str]) -> queue.SimpleQueue[str]:
    out: queue.SimpleQueue[str] = queue.SimpleQueue()

    def read() -> None:
        for line in stream:
            out.put(line)

    threading.Thread(target=read, daemon=True).start()
    return out


def _wait_line(lines: queue.SimpleQueue[str], text: str, timeout_s: float,
               said: list[str]) -> bool:
    """Whether the child says ``text`` within ``timeout_s``; what it says meanwhile goes
    into ``said`` (its reason, if it ends first)."""
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            return False
        said.append(line.strip())
        if text in line:
            return True
        if line.startswith("ended:"):
            return False
    return False


class _NotSettled(Exception):
    """The child ended, or stopped holding force, before the kill (no kill to judge)."""


def run_kill_row(cfg: AppConfig, profile: FirmwareProfile, name: str) -> Result:
    """The row on a fresh plant and child, up to KILL_ATTEMPTS children: the first that
    holds force settled is killed. A row that needed more than one says so in its state
    (``killed (child 2 of 3)``); none that settled: the reasons, failed."""
    cfg = kill_config(cfg)
    reasons: list[str] = []
    for attempt in range(1, KILL_ATTEMPTS + 1):
        try:
            res = _kill_row_once(cfg, profile, name)
        except _NotSettled as exc:
            reasons.append(f"child {attempt}: {exc}")
            continue
        if attempt > 1:
            res.state = f"killed (child {attempt} of {KILL_ATTEMPTS})"
        return res
    return Result(name, False, "not killed", [], None, None, None, 0.0, 0, 0, None, 0.0,
                  reasons)


def _kill_row_once(cfg: AppConfig, profile: FirmwareProfile, name: str) -> Result:
    bus_cfg = BusConfig("virtual", f"kill-{uuid.uuid4().hex}")
    node = open_bus(bus_cfg)
    host, peer = socket_pair()
    ipc = IpcBus(host, channel="kill-plant")
    plant_bus = TwoPort(ipc, node)
    plant = make_plant(replace(cfg, sim=replace(cfg.sim, motion="none", seed=1)), plant_bus,
                       profile)
    runner = RealtimePlantThread(plant)
    force_host, force_peer = socket_pair()
    stop = threading.Event()
    feeder = threading.Thread(target=_feed, args=(plant, runner, ForceSender(force_host), stop),
                              daemon=True)
    proc: subprocess.Popen[bytes] | None = None
    try:
        runner.start()
        if runner.native_id is not None:  # as `qdd run` has its plant: below the loop,
            split = split_cpus()  # off its CPU
            if split is not None:
                os.sched_setaffinity(runner.native_id, split[1])
            realtime_priority(PLANT_PRIORITY, runner.native_id)
        feeder.start()
        proc = _spawn(cfg, profile, peer, force_peer)
        return _kill(cfg, profile, name, proc, plant, runner, bus_cfg)
    finally:
        stop.set()
        feeder.join(2.0)
        force_host.close()
        if proc is not None:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            proc.wait(10.0)
        runner.stop()
        ipc.shutdown()
        plant_bus.shutdown()
        node.shutdown()


def _spawn(cfg: AppConfig, profile: FirmwareProfile, peer: socket.socket,
           force_peer: socket.socket) -> subprocess.Popen[bytes]:
    """The appliance's process, on the two sockets' other ends (closed here after)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (_ROOT, os.environ.get("PYTHONPATH")) if p)}
    fds = (peer.fileno(), force_peer.fileno())
    try:
        proc = subprocess.Popen([sys.executable, "-c", _CHILD, *map(str, fds)],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, pass_fds=fds,
                                start_new_session=True, env=env)
    finally:
        peer.close()
        force_peer.close()
    assert proc.stdin is not None
    with proc.stdin as setup:
        pickle.dump((cfg, profile), setup)
    return proc


def _kill(cfg: AppConfig, profile: FirmwareProfile, name: str,
          child: subprocess.Popen[bytes], plant: VirtualPlant, runner: RealtimePlantThread,
          bus_cfg: BusConfig) -> Result:
    """Wait for the child to hold force settled, then the kill (_NotSettled: it did not)."""
    assert child.stdout is not None
    lines = _lines(open(child.stdout.fileno(), encoding="utf-8", closefd=False))  # noqa: SIM115
    said: list[str] = []
    if not _wait_line(lines, SETTLED, CONTACT_TIMEOUT_S, said):
        raise _NotSettled("never held force settled: " + _ended(child, lines, said))
    held = plant.state.current_a
    if child.poll() is not None or abs(held) < 0.1:
        raise _NotSettled(f"not holding force before the kill ({held:.2f} A): "
                          + _ended(child, lines, said))
    with realtime_for(PLANT_PRIORITY):  # the safe stop and the timing: as systemd's
        return _killed(cfg, profile, name, child, plant, runner, bus_cfg)


def _killed(cfg: AppConfig, profile: FirmwareProfile, name: str,
            child: subprocess.Popen[bytes], plant: VirtualPlant, runner: RealtimePlantThread,
            bus_cfg: BusConfig) -> Result:
    """SIGKILL, (safe-stop,) and the time to zero current."""
    why: list[str] = []
    t_kill = time.monotonic()
    os.kill(child.pid, signal.SIGKILL)
    if name == "sigkill-real-then-safe-stop":
        time.sleep(SAFE_STOP_AFTER_S)
        res = safe_stop_confirmed(bus_cfg, profile, cfg.motor.motor_id)
        if not res.confirmed:
            why.append(f"safe-stop not confirmed: {res.why}")
    limit = profile.command_timeout_ms / 1000.0 + 0.5
    peak = [plant.state.contact_n]
    zero = _until_zero(plant, runner, t_kill, limit, peak)
    if zero is None:
        why.append(f"motor still at {plant.state.current_a:.2f} A {limit:.1f} s after the kill")
    # with the safe stop nothing may pass the limit; without it the motor holds the last
    # command for its own timeout (a second), and only the hard ceiling is a bound
    bound_n = (cfg.safety.force_limit_n if name == "sigkill-real-then-safe-stop"
               else FORCE_LIMIT_CEILING_N)
    if peak[0] > bound_n:
        why.append(f"the force reached {peak[0]:.2f} N after the kill, above {bound_n:g} N")
    return _result(name, why, plant, zero, profile, peak[0])


def _ended(child: subprocess.Popen[bytes], lines: queue.SimpleQueue[str],
           said: list[str]) -> str:
    """What the child said, and how it ended (if it has)."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        child.wait(1.0)  # it said it ended: its exit follows
    while not lines.empty():
        said.append(lines.get().strip())
    code = child.poll()
    if code is None:
        return f"alive; said {said}"
    err = child.stderr.read().decode(errors="replace")[-1500:] if child.stderr else ""
    return f"exited {code}; said {said}; stderr {err!r}"


def _until_zero(plant: VirtualPlant, runner: RealtimePlantThread, t_kill: float,
                limit_s: float, peak: list[float]) -> float | None:
    """Seconds from the kill to zero motor current (None: not within ``limit_s``); the
    true contact force's peak meanwhile goes into ``peak``."""
    while time.monotonic() - t_kill < limit_s:
        with runner.lock:
            current, force = plant.state.current_a, plant.state.contact_n
        peak[0] = max(peak[0], force)
        if abs(current) < 0.01:
            return time.monotonic() - t_kill
        time.sleep(0.001)  # polling the plant thread's state (wall time)
    return None


def _result(name: str, why: list[str], plant: VirtualPlant, zero_s: float | None,
            profile: FirmwareProfile, peak_n: float = math.nan) -> Result:
    bound_s = (0.1 if name == "sigkill-real-then-safe-stop"
               else profile.command_timeout_ms / 1000.0 + 0.05)
    if zero_s is not None and zero_s > bound_s:
        why.append(f"zero current after {zero_s * 1000:.0f} ms, bound {bound_s * 1000:.0f} ms")
    ms = None if zero_s is None else zero_s * 1000.0
    peak = plant.state.contact_n if math.isnan(peak_n) else peak_n
    return Result(name, not why, "killed", [], None, ms, None, peak, 0, 0,
                  None, plant.state.current_a, list(why))


def _no_motor(cfg: AppConfig, profile: FirmwareProfile) -> Result:
    """``qdd safe-stop`` on a channel where no motor answers: not confirmed (it used to
    report success with no sign that a motor heard it; the CLI exits 7)."""
    bus_cfg = BusConfig("virtual", f"nomotor-{uuid.uuid4().hex}")
    res = safe_stop_confirmed(bus_cfg, profile, cfg.motor.motor_id)
    why = [] if not res.confirmed and res.sent > 0 else [
        f"sent {res.sent} zero frames, confirmed {res.confirmed} with no motor on the bus"]
    return Result("safe-stop-no-motor", not why, "refused" if not why else "confirmed", [],
                  None, None, None, 0.0, 0, 0, 0.0, 0.0, why)


def run_kill_rows(cfg: AppConfig, profile: FirmwareProfile, *, only: tuple[str, ...] = (),
                  progress: Callable[[int], None] | None = None) -> list[Result]:
    out = []
    for name in NAMES:
        if not only or name in only:
            out.append(_no_motor(cfg, profile) if name == "safe-stop-no-motor"
                       else run_kill_row(cfg, profile, name))
            if progress is not None:
                progress(1)
    return out


__all__ = ["NAMES", "kill_config", "run_kill_row", "run_kill_rows"]
