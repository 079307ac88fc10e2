"""Shared fixtures: a lockstep bench (plant + driver on a private virtual bus)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from qdd_appliance.plant.params import PlantParams

from .plantbench import Bench, open_bench

__all__ = ["Bench", "make_bench"]


def make_bench(profile: str = "ak60-6-servo", params: PlantParams | None = None,
               seed: int = 1, motor_id: int | None = None) -> Bench:
    return open_bench(profile, motor_id, seed=seed, params=params)


@pytest.fixture
def bench() -> Iterator[Bench]:
    b = make_bench()
    yield b
    b.close()
