"""The suite's order for ``pytest -n 2`` (``--dist worksteal``): the slow tests first, shared
out between the workers, so the run does not end with one long test on one worker.

worksteal hands each worker a contiguous share of the collection at the start (the
first half to one, the rest to the other), and a worker that runs dry takes the back
half of another's queue. :func:`slow_first` reorders the collection so that each share
begins with its part of the known-slow tests (greedily: the next slowest to the share
with the least slow time so far), then the rest of the share in collection order. The
queues' backs, which are stolen and run last, hold the short tests.

:data:`SLOW` holds node ids, or module paths where the module's tests share a
module-scoped fixture (they stay together, in order: the fixture is built once). Its
seconds are the call times of a full run at 04e9cbb, or after its change for a test
this table's commit made shorter (docs/benchmarks.md, "The test suite"); a test
missing from it, or a stale figure, changes only the order.
"""

from __future__ import annotations

from collections.abc import Sequence

import pytest

SLOW: dict[str, float] = {
    "tests/test_link_delay.py": 14.0,  # one module-scoped 14 s scene for both tests
    "tests/test_bench.py::test_bench_force_json_static[5.0]": 11.6,
    "tests/test_link_far.py::test_far_operator_at_1_5_s_one_way": 9.6,
    "tests/test_link_rows.py::test_every_link_row_passes": 8.8,
    "tests/test_bench.py::test_bench_force_json_static[15.0]": 8.2,
    "tests/test_cli.py::test_plant_characterize_backdrive_force_is_the_papers": 7.3,
    "tests/test_protocol_fuzz_decoders.py::test_decoders_total[mit-v3]": 6.4,
    "tests/test_link_satellite.py::"
    "test_a_30_s_link_forms_delivers_acks_and_never_applies_a_superseded_command": 6.2,
    "tests/test_fault_matrix.py::"
    "test_random_fault_sequences_never_energise_fault_or_standby": 5.8,
    "tests/test_calibration_device.py::"
    "test_force_per_amp_on_the_device_path_reads_the_ft300_driver": 5.8,
    "tests/test_protocol_fuzz_decoders.py::test_decoders_total[servo]": 5.6,
    "tests/test_ipcbus.py::"
    "test_the_appliance_reaches_contact_on_a_plant_process_and_ends_at_zero": 4.7,
    "tests/test_kill_rows.py::"
    "test_a_real_sigkill_in_contact_then_the_safe_stop_zeroes_the_motor": 4.5,
    "tests/test_appliance.py::test_holds_force_under_breathing[2.5]": 4.3,
    "tests/test_cli.py::test_signal_stops_real_time_run_at_zero_current[15]": 4.2,
    "tests/test_cli.py::test_signal_stops_real_time_run_at_zero_current[2]": 4.1,
    "tests/test_appliance.py::test_holds_force_under_breathing[10.0]": 4.1,
    "tests/test_appliance.py::test_holds_force_under_breathing[5.0]": 4.0,
    "tests/test_cli_device.py::test_device_run_reads_the_ft300_on_its_serial_port": 3.9,
    "tests/test_force_profile.py::test_the_appliance_tracks_a_ramp_and_a_sine": 3.7,
    "tests/test_fault_matrix.py::test_fault_row_passes[can-fuzz-100k]": 3.7,
    "tests/test_link_bench.py::test_bench_link_measures_telemetry_and_round_trips": 3.6,
    "tests/test_control.py::"
    "test_dither_makes_the_sensorless_estimate_track_under_breathing": 3.5,
    "tests/test_soak.py::test_short_soak_holds_every_invariant": 3.5,
    "tests/test_protocol_fuzz_decoders.py::test_decoders_total[mit-v1]": 3.5,
    "tests/test_cli.py::test_plant_characterize_keeps_what_it_measured_when_a_step_fails": 3.1,
    "tests/test_link_bench.py::test_bench_link_round_trips_under_a_flood": 3.1,
    "tests/test_link_default.py::test_a_fresh_sim_run_is_reachable_on_the_default_port": 3.0,
    "tests/test_cli_device.py::test_device_run_without_ft300_uses_no_sensor": 3.0,
    "tests/test_rig_protocol.py": 7.0,  # a module-scoped fixture
    "tests/test_recording.py": 6.0,  # a module-scoped fixture
    "tests/test_link_security_acl.py": 6.8,  # the module-scoped PKI
    "tests/test_link_security_transport.py": 4.0,  # the module-scoped PKI
}


def _key(nodeid: str) -> str | None:
    """The SLOW entry ``nodeid`` belongs to: its own, or its module's."""
    if nodeid in SLOW:
        return nodeid
    module = nodeid.split("::", 1)[0]
    return module if module in SLOW else None


def _share_sizes(n: int, workers: int) -> list[int]:
    """worksteal's first hand-out of ``n`` tests: worker i takes what is left // (workers - i)."""
    sizes, left = [], n
    for i in range(workers):
        sizes.append(left // (workers - i))
        left -= sizes[-1]
    return sizes


def slow_first(items: Sequence[pytest.Item], workers: int) -> list[pytest.Item]:
    """``items`` reordered as the module doc says, for ``workers`` workers."""
    groups: dict[str, list[pytest.Item]] = {}
    rest: list[pytest.Item] = []
    for item in items:
        key = _key(item.nodeid)
        if key is None:
            rest.append(item)
        else:
            groups.setdefault(key, []).append(item)
    sizes = _share_sizes(len(items), max(1, workers))
    shares: list[list[pytest.Item]] = [[] for _ in sizes]
    load = [0.0] * len(sizes)
    for key in sorted(groups, key=lambda k: -SLOW[k]):
        fits = [i for i in range(len(sizes)) if len(shares[i]) + len(groups[key]) <= sizes[i]]
        i = min(fits or range(len(sizes)), key=lambda j: load[j])
        shares[i].extend(groups[key])
        load[i] += SLOW[key]
    out: list[pytest.Item] = []
    for share, size in zip(shares, sizes, strict=True):
        take = max(0, size - len(share))
        out.extend(share + rest[:take])
        del rest[:take]
    return out + rest
