"""The suite's own order under xdist (tests/slowfirst.py): every test once, the slow ones
first in each worker's share, a module-scoped fixture's module kept together."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .slowfirst import SLOW, slow_first


@dataclass(frozen=True)
class _Item:
    nodeid: str


def _ids(items: list[Any]) -> list[str]:
    return [i.nodeid for i in items]


def test_each_share_starts_with_its_slow_tests_and_keeps_modules_together() -> None:
    far = "tests/test_link_far.py::test_far_operator_at_1_5_s_one_way"
    static5 = "tests/test_bench.py::test_bench_force_json_static[5.0]"
    delay = ["tests/test_link_delay.py::a", "tests/test_link_delay.py::b"]
    assert far in SLOW and static5 in SLOW and "tests/test_link_delay.py" in SLOW
    quick = [f"tests/test_q.py::t{k}" for k in range(20)]
    items = [_Item(n) for n in [*quick[:10], far, *delay, *quick[10:], static5]]
    out = _ids(slow_first(items, 2))  # type: ignore[arg-type]
    assert sorted(out) == sorted(_ids(items))
    first, second = out[:12], out[12:]  # worksteal's first hand-out: 12 and 12
    # the slowest (the delay module, 14 s) to one share, the next two to the other
    assert first[:2] == delay and second[:2] == [static5, far]
    assert first[2:] + second[2:] == quick  # the rest in collection order
    assert _ids(slow_first(items, 1))[:4] == [*delay, static5, far]  # type: ignore[arg-type]
