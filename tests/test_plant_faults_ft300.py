"""The plant's FT300 model and its fault hooks: rate, latency, quantum and noise, contact,
dropout, spikes and NaN samples, through the real driver in lockstep (1 ms ticks; the
bench fixture: tests/faultshelp.py).
"""

from __future__ import annotations

import itertools
import math
import statistics

import pytest

from .faultshelp import make_bench_fixture  # noqa: F401 (the make_bench fixture)
from .plantbench import FREE_MID, MakeBench

# --- force sensor ----------------------------------------------------------------------------


def test_ft300_rate_latency_quantum_and_noise(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)  # probe free, no motion: zero contact
    p = b.plant.params
    b.run(2100)
    assert b.plant.state.contact_n == 0.0 and b.plant.state.v == 0.0
    in_one_second = [s for s in b.forces if 0.5 <= s.t_measured < 1.5]
    assert 99 <= len(in_one_second) <= 101  # 100 Hz
    assert 205 <= len(b.forces) <= 209
    for s in b.forces:
        assert s.t_available == b.plant.ft300.available_at(s.t_measured)
        assert -1e-12 <= s.t_available - s.t_measured - p.ft_latency_s < (
            p.ft_usb_latency_timer_s + 1e-12)
        q = s.force_n / p.ft_quantum_n
        assert q == pytest.approx(round(q), abs=1e-6)
    values = [s.force_n for s in b.forces]
    # zero mean within 4 standard errors of the configured noise
    assert statistics.fmean(values) == pytest.approx(0.0, abs=4 * p.ft_noise_n / len(values) ** 0.5)
    assert statistics.stdev(values) == pytest.approx(p.ft_noise_n, rel=0.15)
    times = [s.t_measured for s in b.forces]
    assert all(0.0095 < t1 - t0 < 0.0105 for t0, t1 in itertools.pairwise(times))


def test_ft300_is_delivered_only_after_its_latency(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    for _ in range(300):
        b.tick()
        for s in b.plant.ft300.poll():
            b.forces.append(s)
        assert all(s.t_available <= b.clock.now() + 1e-12 for s in b.forces)
    assert b.forces


def test_ft300_measures_contact(make_bench: MakeBench) -> None:
    # a stiff power-law stop (no relaxing tissue, an ideal platform), so that the contact
    # is steady and the FT300's internal low-pass has settled on it
    b = make_bench(surface_m=0.005, tissue_stiffness=1e6, tissue_stiffening_per_m=0.0,
                   tissue_relax_fraction=0.0, platform_lead_m=0.0)
    sigma = b.plant.params.ft_noise_n
    truth: dict[int, float] = {}
    for _ in range(800):
        b.tick(1.0)
        truth[round(b.clock.now() * 1000)] = b.plant.state.contact_n
    late = [s for s in b.forces if s.t_measured > 0.5]
    assert len(late) >= 25
    diffs = [s.force_n - truth[round(s.t_measured * 1000)] for s in late]
    assert all(abs(d) < 5 * sigma for d in diffs)  # 5 sigma of the sensor noise
    assert statistics.fmean(diffs) == pytest.approx(0.0, abs=4 * sigma / len(diffs) ** 0.5)
    assert statistics.fmean(s.force_n for s in late) > 5.0


def test_ft_dropout(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(100)
    assert len(b.forces) >= 8
    b.faults.ft_dropout = True
    b.run(30)  # samples already in flight (10 ms latency) still arrive
    n = len(b.forces)
    b.run(200)
    assert len(b.forces) == n
    b.faults.ft_dropout = False
    b.run(100)
    assert len(b.forces) >= n + 8


def test_ft_spike_samples(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(100)
    n = len(b.forces)
    t_set = b.clock.now()
    b.faults.ft_spike_n = 50.0
    b.faults.ft_spike_samples = 5
    b.run(300)
    assert all(abs(s.force_n) < 1.0 for s in b.forces[n:] if s.t_measured <= t_set + 1e-6)
    new = [s.force_n for s in b.forces[n:] if s.t_measured > t_set + 1e-6]
    assert len(new) >= 25
    spiked = [f for f in new if abs(f) > 25.0]
    assert len(spiked) == 5  # exactly that many
    assert all(f == pytest.approx(50.0, abs=1.0) for f in spiked)
    assert all(abs(f) > 25.0 for f in new[:5])
    assert b.faults.ft_spike_samples == 0


def test_ft_nan_samples(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(100)
    assert not any(math.isnan(s.force_n) for s in b.forces)
    n = len(b.forces)
    t_set = b.clock.now()
    b.faults.ft_nan_samples = 4
    b.run(300)
    new = [s.force_n for s in b.forces[n:] if s.t_measured > t_set + 1e-6]
    assert sum(math.isnan(f) for f in new) == 4
    assert all(math.isnan(f) for f in new[:4])
    assert all(math.isfinite(f) for f in new[4:])
