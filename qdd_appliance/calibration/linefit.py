"""A straight line through points, by least squares, or None when the points cannot
carry one (fewer than two distinct abscissae, or non-finite values). Pure."""

from __future__ import annotations

import math
from collections.abc import Sequence


def line(x: Sequence[float], y: Sequence[float]) -> tuple[float, float] | None:
    """(slope, intercept) of the least-squares line y = slope * x + intercept."""
    n = len(x)
    if n < 2 or n != len(y) or not all(math.isfinite(v) for v in (*x, *y)):
        return None
    mx, my = math.fsum(x) / n, math.fsum(y) / n
    sxx = math.fsum((a - mx) ** 2 for a in x)
    if sxx <= 1e-12 * max(1.0, mx * mx) * n:
        return None  # the abscissae (nearly) coincide: any slope fits
    slope = math.fsum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / sxx
    return slope, my - slope * mx


__all__ = ["line"]
