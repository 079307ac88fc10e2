"""A fresh run of configs/sim.toml is reachable where every far-end tool dials by default.

The config is loaded as ``qdd run -c configs/sim.toml`` loads it, with no environment
and no ``--set`` (the suite's own QDD_LINK_LISTEN, tests/conftest.py, is left out), so
the appliance listens on tcp/127.0.0.1:7447; ``qdd monitor --once`` (in-process, no
endpoint flags) and a bare zenoh client find it there. 7447 is one port for the whole
machine: this test holds a machine-wide lock on it, so two runs of it (two xdist workers,
or another checkout's suite) take turns.
"""

from __future__ import annotations

import fcntl
import json
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from qdd_appliance.app.runner import RunOptions, RunResult, run_session
from qdd_appliance.config.app import load_config
from qdd_appliance.config.link import DEFAULT_LISTEN
from qdd_appliance.link.frames import MavCodec
from qdd_appliance.protocol.profiles import load_profile

from .clirun import qdd

LOCK = Path("/tmp/qdd-link-7447.lock")
LOCK_WAIT_S = 120.0  # other holders run one short test each
WAIT_S = 20.0


@pytest.fixture
def port_7447() -> Iterator[None]:
    """The machine-wide turn on 7447 (flock in a helper thread, waited for with a
    timeout; the lock goes with the file descriptor)."""
    fd = LOCK.open("a")
    got = threading.Event()

    def take() -> None:
        fcntl.flock(fd, fcntl.LOCK_EX)
        got.set()

    threading.Thread(target=take, daemon=True, name="lock-7447").start()
    assert got.wait(LOCK_WAIT_S), f"{LOCK} held for over {LOCK_WAIT_S:g} s"
    try:
        yield
    finally:
        fd.close()


def test_a_fresh_sim_run_is_reachable_on_the_default_port(port_7447: None) -> None:
    cfg = load_config("configs/sim.toml", env={})
    assert cfg.link.enabled and cfg.link.session.listen == DEFAULT_LISTEN
    assert DEFAULT_LISTEN == ("tcp/127.0.0.1:7447",)
    stop, result = threading.Event(), RunResult()
    said: list[str] = []

    def run() -> None:
        r = run_session(cfg, load_profile(cfg.motor.profile), RunOptions(lockstep=True),
                        stop, say=said.append)
        result.code, result.reason = r.code, r.reason

    runner = threading.Thread(target=run, name="qdd-run")
    runner.start()
    try:
        r = qdd("monitor", "--once", "--json", "--wait", str(WAIT_S))  # no endpoint flags
        assert r.returncode == 0, (r.stderr, said)
        seen = [json.loads(line) for line in r.stdout.splitlines()]
        assert [v["device"] for v in seen] == ["qdd"], seen
        _a_bare_zenoh_client_hears_the_heartbeat()
    finally:
        stop.set()
        runner.join(WAIT_S)
    assert not runner.is_alive()
    assert result.code == 0, (result.reason, said)
    assert "link: device 'qdd' on zenoh (normal profile)" in said


def _a_bare_zenoh_client_hears_the_heartbeat() -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", '["tcp/127.0.0.1:7447"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    heard = threading.Event()
    frames: list[bytes] = []

    def on(sample: zenoh.Sample) -> None:
        frames.append(sample.payload.to_bytes())
        heard.set()

    with zenoh.open(conf) as s:
        sub = s.declare_subscriber("qdd/qdd/telemetry/HEARTBEAT", on)
        try:
            assert heard.wait(WAIT_S), "no HEARTBEAT on tcp/127.0.0.1:7447"
        finally:
            sub.undeclare()
    msgs = MavCodec(255, 190).parse(frames[0])
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
