"""The real-time scheduler's wait (appliance/loop.py): asleep, then awake to the
deadline, and never a period without its minimum sleep (the kernel's RT throttling)."""

from __future__ import annotations

from qdd_appliance.appliance.loop import MIN_IDLE_SHARE, SPIN_SHARE, DeadlineScheduler


class _Clock:
    """A real-time-like clock: each read advances 1 us; sleeps are recorded."""

    simulated = False

    def __init__(self) -> None:
        self.t = 0.0
        self.sleeps: list[float] = []

    def now(self) -> float:
        self.t += 1e-6
        return self.t

    def sleep_until(self, deadline: float) -> None:
        if deadline > self.t:
            self.sleeps.append(deadline - self.t)
            self.t = deadline


def test_a_light_tick_sleeps_then_waits_the_last_share_awake() -> None:
    clock = _Clock()
    sched = DeadlineScheduler(clock, 1000.0, spin_share=SPIN_SHARE)
    clock.t += 0.0001  # a tick of 0.1 ms
    start = sched.wait()
    assert start >= 0.001  # never before the deadline
    assert len(clock.sleeps) == 1
    assert abs(clock.sleeps[0] - (1.0 - SPIN_SHARE - 0.1) * 0.001) < 5e-6


def test_a_long_tick_still_sleeps_its_minimum() -> None:
    clock = _Clock()
    sched = DeadlineScheduler(clock, 1000.0, spin_share=SPIN_SHARE)
    for _ in range(20):
        clock.t += 0.0008  # 80 % of the period in work: the awake share shrinks
        sched.wait()
        assert clock.sleeps and clock.sleeps[-1] >= MIN_IDLE_SHARE * 0.001 - 1e-9
        clock.sleeps.clear()
    assert sched.stats.missed == 0


def test_simulated_time_never_spins() -> None:
    class _Sim(_Clock):
        simulated = True

    clock = _Sim()
    sched = DeadlineScheduler(clock, 1000.0, spin_share=SPIN_SHARE)
    sched.wait()
    assert clock.sleeps == [clock.sleeps[0]] and clock.sleeps[0] > 0.0009
