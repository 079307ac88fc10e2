"""Overrides for real-time runs of the virtual plant in tests.

In real time the plant runs in its own process (real-time below the loop where the OS
permits), but CI's two cores are busy with other tests, so the plant's statuses and
FT300 samples can still arrive in bursts. The tests that run in real time are about
signals and recording, not about timing: they relax the timing-sensitive interlocks
to their bounds. The interlocks themselves are tested in lockstep
(tests/test_fault_matrix.py), where time is exact.
"""

RELAXED = [
    "--set", "safety.status_timeout_periods=500",
    "--set", "safety.ft_dropout_s=1.0",
    "--set", "safety.deadline_burst=500",
    "--set", "safety.ft_disagree_n=20",
    "--set", "safety.velocity_limit_m_s=0.5",
]
