"""The real-SIGKILL row with the safe stop (bench/killrows.py): an appliance process in
real time, SIGKILLed once it holds force settled, then ``qdd safe-stop``'s function from
a fresh node: the motor at zero (the bench bounds it at 100 ms), the true force under the
limit. The child runs SCHED_FIFO (skipped where that is not permitted), its timing
interlocks at their bounds (as tests/realtime.py has them); a child that trips before it
settles is replaced (the state then says which child was killed). The row without the
safe stop (the motor's own 1 s timeout) runs in ``qdd bench faults`` only: a second
more, and the timeout itself is tests/test_firmware_timeout_check.py's."""

from __future__ import annotations

import pytest

from qdd_appliance.app.rtsched import LOOP_PRIORITY, realtime_for
from qdd_appliance.bench.killrows import run_kill_rows
from qdd_appliance.config.app import load_config
from qdd_appliance.protocol.profiles import load_profile

CFG = load_config("configs/sim.toml", env={})
PROFILE = load_profile(CFG.motor.profile)


def _fifo_permitted() -> bool:
    with realtime_for(LOOP_PRIORITY) as raised:
        return raised


#: without SCHED_FIFO a loaded host starves the child's 250 Hz loop at the touch (under
#: two CPU hogs: 5 and 3 of 6 runs passed, docs/benchmarks.md "The real kill")
needs_fifo = pytest.mark.skipif(not _fifo_permitted(),
                                reason="SCHED_FIFO not permitted here (root or rtprio)")


@needs_fifo
def test_a_real_sigkill_in_contact_then_the_safe_stop_zeroes_the_motor() -> None:
    (res,) = run_kill_rows(CFG, PROFILE, only=("sigkill-real-then-safe-stop",))
    # the row's 100 ms bound is wall time, which tests do not judge: everything else
    assert not [w for w in res.why if not w.startswith("zero current after")], res.why
    assert res.state.startswith("killed")
    assert res.detected_ms is not None and abs(res.motor_current_a) < 0.01
    assert res.peak_force_n <= CFG.safety.force_limit_n
