"""The FT300's lagged innovation, on the filter core (filtercore.py).

FT300 samples arrive late (about 10 ms) and asynchronously. Each is compared with the
filter's prediction of the sensor at the time the sample was taken, from a short
history, and the innovation is applied now. This is the standard lagged-innovation
approximation. Samples far outside the innovation's spread are gated; a run of them
means the filter was wrong, and re-opens its contact-force variance."""

from __future__ import annotations

import math

from . import kernels as kn
from .discrete import FC, VP
from .filtercore import FilterCore


class LaggedFilter(FilterCore):
    """The filter core with the FT300's samples fused (see the module)."""

    def _correct_ft(self, y: float) -> None:
        """A scalar update with an FT300 innovation ``y`` (the lagged one): k = P h / s,
        x += k y, P -= k (P h)^T (the optimal gain's form, symmetric by construction)."""
        kn.correct_ft(self._xf, self.P, self._h, self._r_ft, y, self._txf)

    def update_force(self, force_n: float, t_measured: float) -> bool:
        """Fuse one FT300 sample taken at ``t_measured`` (in the split phase: the latest
        sample is known at once, and fused by :meth:`finish`). False if refused."""
        if not math.isfinite(force_n):
            self.ft_rejected += 1
            return False
        self.measured_force_n, self.measured_force_t = force_n, t_measured
        if not (self._fused and self.initialised):
            return False
        if self._period_key is not None:
            self._deferred.append((force_n, t_measured))
            return True
        return self._fuse_force(force_n, t_measured)

    def _fuse_force(self, force_n: float, t_measured: float) -> bool:
        """The FT300 sample's lagged innovation, gated (see the module)."""
        m = self.model
        z = force_n - m.gravity_n + m.rail_friction(self._xf.item(VP))
        fb_then, var_then = self._belt_force_at(t_measured)
        y = z - fb_then
        s = var_then + self._r_ft
        if y * y > self.tuning.innovation_gate ** 2 * s:
            self._gated_in_row += 1
            if self._gated_in_row < self.tuning.gate_resync:
                self.ft_rejected += 1
                return False
            # consistent outliers: the filter was wrong; re-open its contact-force variance
            self.P[FC, FC] = max(float(self.P[FC, FC]), min(y * y, 400.0))
        self._gated_in_row = 0
        self._correct_ft(y)
        self._record()
        return True

    def _belt_force_at(self, t: float) -> tuple[float, float]:
        for ts, fb, var in reversed(self._history):
            if ts <= t + 1e-9:
                return fb, var
        if self._history:
            _, fb, var = self._history[0]
            return fb, var
        return self._sensor_prediction()

    def _sensor_prediction(self) -> tuple[float, float]:
        """The FT300's belt-side force h x and its variance h P h^T (kernels.py)."""
        return kn.sensor_prediction(self._xf, self.P, self.k_belt, self.c_belt)

    def _record(self) -> None:
        """The sensor prediction now, for the FT300's lagged innovation: once per instant
        (after the encoder's correction, or at the estimate if none came), and only when
        fused (nothing else reads it)."""
        if not self._fused:
            return
        entry = (self.t, *self._sensor_prediction())
        hist = self._history
        if hist and hist[-1][0] == self.t:
            hist[-1] = entry  # the same instant, corrected: the newer belief replaces it
        else:
            hist.append(entry)


__all__ = ["LaggedFilter"]
