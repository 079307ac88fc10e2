"""The emulated firmware tests' make_bench fixture (seed 1): every bench closed at the end."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .plantbench import MakeBench, bench_factory


@pytest.fixture(name="make_bench")
def make_bench_fixture() -> Iterator[MakeBench]:
    with bench_factory(seed=1, collect_forces=False) as make:
        yield make
