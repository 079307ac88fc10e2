"""The appliance process the real-SIGKILL rows kill (:mod:`.killrows`): reads the
configuration and firmware profile (a pickle on stdin), runs the appliance on the
inherited inter-process CAN bus and FT300 socket (their file descriptors in ``argv[1]``
and ``argv[2]``), and
prints ``IN_CONTACT`` once the probe holds force. It runs until it is killed."""

from __future__ import annotations

import pickle
import socket
import sys
import threading

from ..app.rig import appliance_on
from ..clock import MonotonicClock
from ..plant.ipcbus import IpcBus
from ..plant.ipcforce import IpcForceSource
from ..safety.states import State


def main() -> None:
    can_fd, force_fd = int(sys.argv[1]), int(sys.argv[2])
    cfg, profile = pickle.load(sys.stdin.buffer)
    bus = IpcBus(socket.socket(fileno=can_fd), channel="kill-child")
    force = IpcForceSource(socket.socket(fileno=force_fd))
    app = appliance_on(cfg, profile, bus, MonotonicClock(), force)
    said = [False]

    def on_tick(now: float) -> None:
        if not said[0] and app.state is State.IN_CONTACT:
            said[0] = True
            sys.stdout.write("IN_CONTACT\n")
            sys.stdout.flush()

    try:
        app.run(threading.Event(), on_tick=on_tick)
    finally:
        sys.stdout.write(f"ended: {app.exit_reason or 'without a reason'} "
                         f"({app.state.name}: {app.machine.fault_cause})\n")
        sys.stdout.flush()


__all__ = ["main"]
