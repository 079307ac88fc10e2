"""The plant fault tests' make_bench fixture (seed 3, forces collected): all closed at the end."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .plantbench import MakeBench, bench_factory


@pytest.fixture(name="make_bench")
def make_bench_fixture() -> Iterator[MakeBench]:
    with bench_factory(seed=3, collect_forces=True) as make:
        yield make
