"""The appliance process the real-SIGKILL rows kill (:mod:`.killrows`): reads the
configuration and firmware profile (a pickle on stdin), runs the appliance on the
inherited inter-process CAN bus and FT300 socket (their file descriptors in ``argv[1]``
and ``argv[2]``), and
says its scheduler (SCHED_FIFO where permitted, as the service runs), prints
``IN_CONTACT`` at the touch and ``SETTLED`` once the probe has held its force
(:data:`HOLD_S` in contact, the estimate within :data:`SETTLED_BAND_N` of the
setpoint). It runs until it is killed."""

from __future__ import annotations

import pickle
import socket
import sys
import threading

from ..app.rig import appliance_on
from ..app.rtsched import ensure_realtime, on_cpus, split_cpus
from ..clock import MonotonicClock
from ..plant.ipcbus import IpcBus
from ..plant.ipcforce import IpcForceSource
from ..safety.states import State

SETTLED = "SETTLED"  # the line the parent waits for before the kill
HOLD_S = 0.5  # in contact this long (its clock: real time)...
SETTLED_BAND_N = 1.0  # ...and the estimated force this close to the setpoint


def main() -> None:
    can_fd, force_fd = int(sys.argv[1]), int(sys.argv[2])
    cfg, profile = pickle.load(sys.stdin.buffer)
    bus = IpcBus(socket.socket(fileno=can_fd), channel="kill-child")
    force = IpcForceSource(socket.socket(fileno=force_fd))
    app = appliance_on(cfg, profile, bus, MonotonicClock(), force)
    said: list[str] = []

    def say(line: str) -> None:
        said.append(line)
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

    def on_tick(now: float) -> None:
        if len(said) == 2 or app.state is not State.IN_CONTACT:
            return
        if not said:
            say("IN_CONTACT")
        est = app.estimate
        if (now - app.machine.since >= HOLD_S and est is not None
                and abs(est.force_n - app.setpoint_n) <= SETTLED_BAND_N):
            say(SETTLED)

    split = split_cpus()
    try:  # the loop as `qdd run` and the service run it: SCHED_FIFO where permitted, on
        with on_cpus(split[0] if split else None):  # the last CPU (the plant: the others)
            sys.stdout.write(f"sched: {ensure_realtime()}\n")
            app.run(threading.Event(), on_tick=on_tick)
    finally:
        sys.stdout.write(f"ended: {app.exit_reason or 'without a reason'} "
                         f"({app.state.name}: {app.machine.fault_cause})\n")
        sys.stdout.flush()


__all__ = ["HOLD_S", "SETTLED", "SETTLED_BAND_N", "main"]
