"""A prediction of the present for a far operator: :class:`Predictor`, pure.

On a link tens of seconds long, the last figures are the past. The appliance's own
model of the near future is simple and known: in IN_CONTACT the force controller holds
the setpoint (commands step it: no ramp), and the probe rides the tissue's breathing,
a periodic motion. So the prediction of *now* is:

- force: the last setpoint while IN_CONTACT (the controller's settling, well under a
  second, is far shorter than the link); elsewhere none;
- position: the breathing fitted to the received positions (period from the
  mean crossings, then mean, amplitude and phase by least squares), evaluated at
  now; none until ``MIN_CYCLES`` breathing cycles have been seen, or when the fit
  explains little of the motion (residual over ``MAX_RESIDUAL`` of the spread).

Every predicted figure is returned apart from the measured ones, with its horizon (how
far past the last sample it reaches), so a view can mark it as predicted.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

WINDOW_S = 30.0  # positions kept for the fit
MIN_CYCLES = 2
MAX_RESIDUAL = 0.3  # residual RMS over the positions' standard deviation
IN_CONTACT = 3  # QDD_STATE


@dataclass(frozen=True, slots=True)
class Prediction:
    horizon_s: float  # how far past the last sample the prediction reaches
    force_n: float  # NaN: none
    position_mm: float  # NaN: none
    period_s: float  # the fitted breathing period (NaN: none)


class Predictor:
    """Feed :meth:`add` with what each sample said and when it was true (the monitor's
    clock: receive time less the link delay); :meth:`predict` for ``now``."""

    def __init__(self, window_s: float = WINDOW_S) -> None:
        self.window_s = window_s
        self._xs: deque[tuple[float, float]] = deque()
        self._last: tuple[float, int, float] | None = None  # t, state, setpoint

    def add(self, t: float, state: int, setpoint_n: float, position_mm: float) -> None:
        self._last = (t, state, setpoint_n)
        if state != IN_CONTACT or not math.isfinite(position_mm):
            self._xs.clear()  # out of contact: no breathing to ride
            return
        self._xs.append((t, position_mm))
        while self._xs and t - self._xs[0][0] > self.window_s:
            self._xs.popleft()

    def predict(self, now: float) -> Prediction | None:
        if self._last is None:
            return None
        t, state, setpoint = self._last
        force = setpoint if state == IN_CONTACT else math.nan
        position, period = self._breathing(now)
        return Prediction(max(0.0, now - t), force, position, period)

    def _breathing(self, now: float) -> tuple[float, float]:
        if len(self._xs) < 8:
            return math.nan, math.nan
        t = np.array([p[0] for p in self._xs])
        x = np.array([p[1] for p in self._xs])
        sign = np.signbit(x - x.mean())
        ups = t[1:][sign[:-1] & ~sign[1:]]  # upward mean crossings
        if len(ups) < MIN_CYCLES + 1:
            return math.nan, math.nan
        period = float(np.diff(ups).mean())
        w = 2.0 * math.pi / period
        basis = np.column_stack([np.ones_like(t), np.sin(w * t), np.cos(w * t)])
        coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
        residual = float(np.sqrt(np.mean((basis @ coef - x) ** 2)))
        if residual > MAX_RESIDUAL * float(x.std()):
            return math.nan, period
        at = np.array([1.0, math.sin(w * now), math.cos(w * now)])
        return float(at @ coef), period


__all__ = ["IN_CONTACT", "Prediction", "Predictor"]
