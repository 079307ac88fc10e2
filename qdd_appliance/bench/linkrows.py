"""Fault rows through a real zenoh session on loopback (issue 15): what reaches the
command key of a signed link and must never act, and a real loss of the operator.

One rig serves the rows, in order: the appliance on the virtual plant in lockstep,
paced to real time on its own thread (zenoh's threads and the link service's get the
CPU, and link loss is decided in wall time), its :class:`~..link.service.LinkService`
listening on a free loopback port with a signing key, and an operator station
(:class:`~..link.station.operator.Operator`, the one ``qdd cmd`` uses) with that key.
The operator arms; once the probe holds force, each row puts its payload on the wire
and checks that nothing acted (the setpoint, the state, the service's counters), and
that the service still answers a good command after it:

- ``link-malformed``: 200 payloads of random bytes and of good frames cut or flipped;
- ``link-unsigned``: a well-formed set-force without a signature;
- ``link-cross-device``: a set-force the real operator signed for another device;
- ``link-replayed``: a signed set-force captured on the wire, sent again;
- ``link-expired``: a set-force signed now whose expiry passed 50 s ago;
- ``link-oversized``: one 1 MB payload;
- ``link-bare-tokens``: 100 presence tokens with no heartbeat behind them;
- ``link-long-refusal``: a refused set-force's reason, longer than a STATUSTEXT, whole;
- ``link-unknown-param``: a parameter set of a name the appliance does not have;
- ``link-replayed-after-restart``: a signed set-force captured, the link service
  restarted (its replay state in a file; the restart is a link loss: STANDBY), the copy
  sent again;
- ``link-loss-session``: the operator's session closes (no heartbeat, no token): the
  link-loss policy releases, the probe ends in STANDBY at zero current.

The rows' ``detected`` figures are wall-clock here (the session's timing is real).
"""

from __future__ import annotations

import queue
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..config.app import AppConfig
from ..config.link import SigningConfig
from ..link import keys
from ..link.builders import command_long
from ..link.dialect import qdd as mav2
from ..link.frames import MavCodec
from ..link.session import LinkConfig, close_session, open_session, undeclare
from ..link.station.operator import Operator
from ..link.station.requests import CommandResult, UnknownParam
from ..protocol.profiles import FirmwareProfile
from ..safety.faults import fault_names
from ..safety.states import State
from .faults import Result
from .linkedrig import KEY, SETTLE_S, TARGET_N, WAIT_S, LinkRig, link_rig

# --- the rows -----------------------------------------------------------------------


@dataclass
class Check:
    why: list[str] = field(default_factory=list)

    def that(self, ok: bool, what: str) -> None:
        if not ok:
            self.why.append(what)


def _still_good(rig: LinkRig, c: Check, value: float) -> None:
    """The service still answers a good, signed command: set-force ``value``."""
    res = rig.operator.send_command(rig.device, "set-force", value, retries=2, timeout=2.0)
    c.that(res.accepted, f"a good set-force {value:g} afterwards: {res.describe()}")


def _unmoved(rig: LinkRig, c: Check, setpoint: float, executed: int) -> None:
    app = rig.app
    c.that(app.setpoint_n == setpoint, f"setpoint moved to {app.setpoint_n:g} N")
    c.that(app.state is State.IN_CONTACT, f"state {app.state.name}, not IN_CONTACT"
           + (f" ({app.machine.fault_cause})" if app.machine.fault_cause else ""))
    c.that(rig.service.stats().gate.executed == executed,
           f"{rig.service.stats().gate.executed - executed} commands executed")


def _row_malformed(rig: LinkRig, c: Check) -> None:
    rng = random.Random(15)
    signing = SigningConfig(KEY, link_id=3).for_device(rig.device, 1)
    good = MavCodec(255, 190, signing=signing, clock=time.time).pack(
        _set_force(rig, 7.0, time.time() + 10.0))
    before = rig.service.stats().codec.rejected() + rig.service.stats().codec.garbage_bytes
    for k in range(200):
        if k % 2:
            payload = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 281)))
        else:
            flip = bytearray(good[:rng.randrange(1, len(good) + 1)])
            i = rng.randrange(len(flip))
            flip[i] ^= 1 << rng.randrange(8)
            payload = bytes(flip)
        rig.put(payload)
    c.that(rig.wait(lambda: rig.service.stats().codec.rejected()
                    + rig.service.stats().codec.garbage_bytes > before),
           "nothing of the garbage was counted")


def _set_force(rig: LinkRig, value: float, expires_at: float,
               rid: int = 0) -> mav2.MAVLink_command_long_message:
    return command_long(mav2.MAV_CMD_QDD_SET_FORCE, target_system=1, target_component=25,
                        expires_at=expires_at, request_id=rid or random.randint(1, 1 << 20),
                        params=(value,))


def _row_unsigned(rig: LinkRig, c: Check) -> None:
    before = rig.service.stats().codec.unsigned
    rig.put(MavCodec(255, 190).pack(_set_force(rig, 7.0, time.time() + 10.0)))
    c.that(rig.wait(lambda: rig.service.stats().codec.unsigned > before),
           "the unsigned frame was not counted as unsigned")


def _capture(rig: LinkRig, device: str, value: float, *, answered: bool) -> bytes:
    """The frame the real operator puts on ``qdd/<device>/cmd``, taken off the wire (a
    tap in its own session)."""
    got: queue.Queue[bytes] = queue.Queue()
    with Operator(LinkConfig(connect=(rig.endpoint,)), name="victim", passive=True,
                  signing=SigningConfig(KEY, link_id=7)) as victim:
        tap = victim.session.declare_subscriber(keys.device_keys(device).cmd,
                                                lambda s: got.put(s.payload.to_bytes()))
        victim.send_command(device, "set-force", value, retries=0,
                            timeout=WAIT_S if answered else 0.5)
        undeclare(tap)
    return got.get(timeout=WAIT_S)


def _row_cross_device(rig: LinkRig, c: Check) -> None:
    frame = _capture(rig, "bed-2", 7.0, answered=False)
    before = rig.service.stats().codec.bad_signature
    rig.put(frame)
    c.that(rig.wait(lambda: rig.service.stats().codec.bad_signature > before),
           "a frame signed for bed-2 was not refused as a bad signature")


def _row_replayed(rig: LinkRig, c: Check) -> None:
    frame = _capture(rig, rig.device, 6.0, answered=True)
    c.that(rig.app.setpoint_n == 6.0, f"the captured set-force 6 did not run "
                                      f"({rig.app.setpoint_n:g} N)")
    _still_good(rig, c, TARGET_N)  # back to the target: the replay must not move it
    before, executed = rig.service.stats().codec.replayed, rig.service.stats().gate.executed
    rig.put(frame)
    c.that(rig.wait(lambda: rig.service.stats().codec.replayed > before),
           "the replayed frame was not refused as a replay")
    time.sleep(SETTLE_S)
    _unmoved(rig, c, TARGET_N, executed)


def _row_expired(rig: LinkRig, c: Check) -> None:
    """Signed now, but its expiry passed 50 s ago (a command that sat in a queue)."""
    signing = SigningConfig(KEY, link_id=3).for_device(rig.device, 1)
    frame = MavCodec(255, 190, signing=signing, clock=time.time).pack(
        _set_force(rig, 7.0, time.time() - 50.0))
    gate = rig.service.stats().gate
    before = sum(gate.refused.values())
    rig.put(frame)
    c.that(rig.wait(lambda: sum(rig.service.stats().gate.refused.values()) > before),
           "the expired set-force was not refused")
    refused = rig.service.stats().gate.refused
    c.that(any("expired" in reason for reason in refused),
           f"refused, but not as expired: {refused}")


def _row_oversized(rig: LinkRig, c: Check) -> None:
    before = rig.service.stats().oversized
    rig.put(b"\xfd" * (1 << 20))
    c.that(rig.wait(lambda: rig.service.stats().oversized > before),
           "the 1 MB payload was not dropped as oversized")


def _row_bare_tokens(rig: LinkRig, c: Check) -> None:
    """100 liveliness tokens with no heartbeat behind them are no operators."""
    session = open_session(LinkConfig(connect=(rig.endpoint,)))
    try:
        tokens = [session.liveliness().declare_token(keys.operator_presence(f"bare-{i}"))
                  for i in range(100)]
        rig.wait(lambda: rig.service.stats().tokens > 100, 2.0)
        ops = rig.service.stats().operators
        c.that(ops == (keys.operator_presence("rows"),),
               f"the operators present are {ops}, not the one that beats")
        for t in tokens:
            undeclare(t)
    finally:
        close_session(session)


def _row_replayed_after_restart(rig: LinkRig, c: Check) -> None:
    """A signed set-force captured, the link service restarted (its replay state in a
    file), the copy sent again: refused. The restart is a link loss: the appliance
    releases to STANDBY, and the copy must not set a force there either."""
    frame = _capture(rig, rig.device, 6.0, answered=True)
    _still_good(rig, c, TARGET_N)
    rig.restart_service()
    c.that(rig.wait(lambda: rig.app.state is State.STANDBY),
           f"the restart (a link loss) did not release: {rig.app.state.name}")
    executed = rig.service.stats().gate.executed
    rig.put(frame)
    c.that(rig.wait(lambda: rig.service.stats().codec.replayed >= 1),
           "the copy was not refused as a replay after the restart")
    time.sleep(SETTLE_S)
    c.that(rig.app.setpoint_n == TARGET_N, f"setpoint moved to {rig.app.setpoint_n:g} N")
    c.that(rig.service.stats().gate.executed == executed, "the copy was executed")
    res = _arm(rig)  # back in contact for the next row
    c.that(res.accepted and rig.wait(lambda: rig.app.state is State.IN_CONTACT),
           f"could not arm again after the restart: {res.describe()}")


def _row_long_refusal(rig: LinkRig, c: Check) -> None:
    """A refusal's reason arrives whole (it used to be cut at 50 bytes)."""
    before = rig.app.setpoint_n
    res = rig.operator.send_command(rig.device, "set-force", 50.0, retries=1, timeout=2.0)
    c.that(not res.accepted and rig.app.setpoint_n == before,
           f"a set-force of 50 N was accepted ({rig.app.setpoint_n:g} N)")
    c.that(len(res.text) > 50 and "above" in res.text and res.text.rstrip().endswith(")"),
           f"the reason did not arrive whole: {res.text!r}")


def _row_unknown_param(rig: LinkRig, c: Check) -> None:
    """A set of a parameter the appliance does not have is refused with the reason."""
    try:
        res = rig.operator.param_set(rig.device, "SAF_NOPE", 1.0, timeout=2.0)
    except UnknownParam as exc:
        c.that("SAF_NOPE" in str(exc), f"refused without naming the parameter: {exc}")
        return
    c.that(not res.accepted and "SAF_NOPE" in res.text,
           f"an unknown parameter: accepted {res.accepted}, {res.text!r}")


ROWS: tuple[tuple[str, Callable[[LinkRig, Check], None], str], ...] = (
    ("link-malformed", _row_malformed, "200 garbage and corrupted frames"),
    ("link-unsigned", _row_unsigned, "a set-force without a signature"),
    ("link-cross-device", _row_cross_device, "signed for bed-2"),
    ("link-replayed", _row_replayed, "a captured signed set-force, again"),
    ("link-expired", _row_expired, "its expiry passed 50 s ago"),
    ("link-oversized", _row_oversized, "one 1 MB payload"),
    ("link-bare-tokens", _row_bare_tokens, "100 presences without heartbeats"),
    ("link-long-refusal", _row_long_refusal, "its reason arrives whole"),
    ("link-unknown-param", _row_unknown_param, "refused, named"),
    ("link-replayed-after-restart", _row_replayed_after_restart,
     "captured, the service restarted, sent again"),
)
NAMES = (*(name for name, _, _ in ROWS), "link-loss-session")


def _result(rig: LinkRig, name: str, c: Check, expected: State,
            detected_s: float | None = None) -> Result:
    app = rig.app
    if app.state is not expected:
        c.why.append(f"ended in {app.state.name}, expected {expected.name}")
    if rig.hot[0]:
        c.why.append(f"{rig.hot[0]} non-zero commands sent in FAULT or STANDBY")
    if rig.errors:
        c.why.append(f"the loop raised {rig.errors[0]!r}")
    ms = None if detected_s is None else detected_s * 1000.0
    return Result(name, not c.why, app.state.name, fault_names(app.machine.faults), None, ms,
                  None, rig.peak[0], 0, rig.hot[0], app.motor.last_command_current_a,
                  rig.plant.state.current_a, list(c.why))


def _loss(rig: LinkRig) -> Result:
    """The operator's session closes in contact: no heartbeat, no token."""
    c = Check()
    t0 = time.monotonic()
    rig.operator.close()
    rig.op = None
    c.that(rig.wait(lambda: rig.app.state is State.STANDBY, 3 * WAIT_S),
           "not in STANDBY after the operator left")
    took = time.monotonic() - t0
    rig.wait(lambda: abs(rig.plant.state.current_a) < 0.05, 1.0)
    c.that(abs(rig.plant.state.current_a) < 0.05,
           f"motor still carries {rig.plant.state.current_a:.2f} A")
    return _result(rig, "link-loss-session", c, State.STANDBY, took)


def _arm(rig: LinkRig) -> CommandResult:
    """Arm once the appliance would take it (the FT300 streams a moment after boot)."""
    end = time.monotonic() + WAIT_S
    while True:
        res = rig.operator.send_command(rig.device, "arm", retries=3, timeout=2.0)
        if res.accepted or time.monotonic() > end:
            return res
        time.sleep(0.2)  # refused (not ready yet): ask again


def run_link_rows(cfg: AppConfig, profile: FirmwareProfile, *,
                  only: tuple[str, ...] = (),
                  progress: Callable[[int], None] | None = None) -> list[Result]:
    """The rows above on one rig (``only``: those names; the loss row is always last)."""
    out: list[Result] = []
    with link_rig(cfg, profile) as rig:
        res = _arm(rig)
        if not (res.accepted and rig.wait(lambda: rig.app.state is State.IN_CONTACT)):
            why = (f"no contact to start from: arm {res.describe()}, "
                   f"{rig.app.state.name} {rig.app.machine.fault_cause}")
            return [_result(rig, name, Check([why]), State.IN_CONTACT) for name in NAMES
                    if not only or name in only]
        for name, row, _note in ROWS:
            if only and name not in only:
                continue
            c = Check()
            setpoint, executed = rig.app.setpoint_n, rig.service.stats().gate.executed
            row(rig, c)
            time.sleep(SETTLE_S)  # whatever got through would have acted by now
            if name not in ("link-replayed", "link-replayed-after-restart",
                            "link-long-refusal"):  # these check what they hand over
                _unmoved(rig, c, setpoint, executed)
            _still_good(rig, c, TARGET_N)
            out.append(_result(rig, name, c, State.IN_CONTACT))
            if progress is not None:
                progress(1)
        if not only or "link-loss-session" in only:
            out.append(_loss(rig))
            if progress is not None:
                progress(1)
    return out


__all__ = ["NAMES", "ROWS", "link_rig", "run_link_rows"]
