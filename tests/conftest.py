"""Shared fixtures: a lockstep bench (plant + driver on a private virtual bus)."""

from __future__ import annotations

import os
import random
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from qdd_appliance.plant.params import PlantParams

from .plantbench import Bench, open_bench
from .slowfirst import slow_first

__all__ = ["Bench", "make_bench"]

# PYTHONDONTWRITEBYTECODE may be set (it is on the machine CI runs on). Without bytecode
# caches every process the suite starts (each xdist worker's collection, the CLI and
# plant processes, the appliances the kill rows kill) compiles the package, its 25k-line
# MAVLink dialect and pytest's rewritten test modules again: the suite writes them.
sys.dont_write_bytecode = False
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)


def _ephemeral_low() -> int:
    """The lowest port the kernel hands out by itself (bind to 0, a connect's source)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _free_port() -> int:
    """A loopback port free now, below the kernel's ephemeral range. It is used for the
    whole run but not held in between: a port the kernel had picked could be handed out
    again meanwhile (to another test's listener on port 0, or as a connection's source
    port), and a run's link would then fail to listen on it."""
    rng = random.SystemRandom()
    for _ in range(200):
        port = rng.randrange(10000, _ephemeral_low())
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# configs/sim.toml has the link on, listening on tcp/127.0.0.1:7447: every test process
# (each xdist worker: each imports this file; and the subprocesses it starts, which
# inherit it) listens on a free port of its own instead (a layered override), so
# parallel runs never contend for 7447. Set here in every process, not inherited from
# the xdist controller. The one test of the default port (tests/test_link_default.py)
# takes 7447 under a machine-wide lock.
os.environ["QDD_LINK_LISTEN"] = f"tcp/127.0.0.1:{_free_port()}"


@pytest.hookimpl(optionalhook=True)  # xdist's hook: without xdist, never called
def pytest_configure_node(node: Any) -> None:
    """xdist, on the controller: tell each worker the scheduler (a worker's own --dist
    option reads "no")."""
    node.workerinput["qdd_dist"] = node.config.getoption("dist")


@pytest.hookimpl(trylast=True)  # after -k and -m have deselected
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under xdist's worksteal, each worker's first share starts with its part of the
    slow tests (tests/slowfirst.py). Every worker collects, and orders, the same way."""
    given = getattr(config, "workerinput", {})
    workers = int(given.get("workercount", 1))
    if workers > 1 and given.get("qdd_dist") == "worksteal":
        items[:] = slow_first(items, workers)


def make_bench(profile: str = "ak60-6-servo", params: PlantParams | None = None,
               seed: int = 1, motor_id: int | None = None) -> Bench:
    return open_bench(profile, motor_id, seed=seed, params=params)


@pytest.fixture
def bench() -> Iterator[Bench]:
    b = make_bench()
    yield b
    b.close()
