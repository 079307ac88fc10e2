"""A running check of the motor's force per amp against the FT300 (fused mode only).

The motor's force balance, referred to the belt at the motor side (kalman.py),

    Kf i = M dv/dt + c v + f_gear(v) + Fb,

with Fb the belt force the FT300 reads (z = F_ft - F_g + f_rail, as lagged.py fuses it).
Each FT300 sample is paired with the current and the motor's speed at the time it was
taken (from a short ring the loop fills after its command), and a recursive least
squares with a forgetting factor fits

    y = z + c v + M a = Kf i - f_c tanh(v / v_s) - b

for (Kf, f_c, b). The friction level f_c is fitted, not believed, and the offset b takes
what is constant: the probe's weight as believed against its true one, the sensor's tare.
Only samples while the gearbox slides (|v| above ``slide_speed_m_s``, so its friction has
a known sign) and in contact (the FT300 above ``contact_n``) are used; the tissue's
damping acts on the probe side, inside Fb, so it biases nothing. What is left unmodelled
(the motor's damping as believed, the belt's mode) enters as noise.

:meth:`KtCheck.ratio` is the fitted Kf over the model's, once the fit's own spread on it
(in units of a 1 N residual) is below ``confident_pct``, after MIN_SAMPLES samples: fast
enough to act within the contact transient. A non-finite or diverging fit is dropped
(the check restarts from the model) and counted in :attr:`KtCheck.rejected`. The bands
and what they do are the appliance's (appliance/ktwatch.py)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from .model import NominalModel

RING = 32  # ticks of (t, current, speed) kept: an FT300 sample is ~10 ms late
MIN_SAMPLES = 10  # fitted samples before the fit is believed at all


@dataclass(frozen=True, slots=True)
class KtCheckParams:
    forgetting: float = 0.998  # per FT300 sample (100 Hz: a memory of ~5 s)
    slide_speed_m_s: float = 0.004  # the gearbox slides for sure above this
    contact_n: float = 1.0  # FT300 force above which the probe is in contact
    prior_pct: float = 20.0  # the prior's spread on Kf (% of the model's)
    #: the fit runs this long after each contact, then holds (the contact transient's
    #: currents identify Kf; breathing alone left the fit swinging by 10-25 %)
    window_s: float = 1.0
    confident_pct: float = 5.0  # the fit's spread on Kf below which it is believed


class KtCheck:
    """The recursive least squares of the module, three parameters in scalars."""

    def __init__(self, model: NominalModel, params: KtCheckParams | None = None) -> None:
        self.model = model
        self.params = p = params or KtCheckParams()
        self._ring: deque[tuple[float, float, float]] = deque(maxlen=RING)
        self._lam = p.forgetting
        self.rejected = 0  # fits dropped as non-finite or diverging
        self.used = 0  # samples fitted since the last restart
        self.restart()
        self._conf2 = (p.confident_pct / 100.0 * model.force_per_amp) ** 2
        self._prior2 = (p.prior_pct / 100.0 * model.force_per_amp) ** 2

    def restart(self) -> None:
        """Back to the model's belief (the prior)."""
        m, p = self.model, self.params
        self.theta = [m.force_per_amp, m.gear_coulomb_n, 0.0]
        sk = p.prior_pct / 100.0 * m.force_per_amp
        self.P = [[sk * sk, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, 0.0, 4.0]]
        self.used = 0

    def see(self, t: float, current_a: float, speed_m_s: float) -> None:
        """One tick: the current in force and the motor's speed at ``t``."""
        self._ring.append((t, current_a, speed_m_s))

    def _at(self, t: float) -> tuple[float, float, float] | None:
        """(current, speed, acceleration) of the tick interval that ends at or before ``t``
        (None if the ring does not hold it). The acceleration is the speed's change over
        that interval, the one the current was in force over: the force balance holds
        interval by interval."""
        ring = self._ring
        for k in range(len(ring) - 1, 0, -1):
            t1, i1, v1 = ring[k]
            if t1 <= t + 1e-9:
                t0, _, v0 = ring[k - 1]
                return i1, v1, (v1 - v0) / (t1 - t0) if t1 > t0 else 0.0
        return None

    def update(self, force_n: float, t_measured: float) -> bool:
        """Fit one FT300 sample (deferred work); True if it was used."""
        p, m = self.params, self.model
        if not (math.isfinite(force_n) and force_n > p.contact_n):
            return False
        at = self._at(t_measured)
        if at is None:
            return False
        i, v, a = at
        if abs(v) < p.slide_speed_m_s or not math.isfinite(i + v + a):
            return False
        z = force_n - m.gravity_n + m.rail_friction(v)
        y = z + m.damping_n_s_per_m * v + m.reflected_mass_kg * a
        self._fit((i, -math.tanh(v / m.friction_velocity_m_s), -1.0), y)
        return True

    def _fit(self, phi: tuple[float, float, float], y: float) -> None:
        th, pm = self.theta, self.P
        lam = self._lam if pm[0][0] < self._prior2 else 1.0  # no wind-up past the prior
        ph = [pm[r][0] * phi[0] + pm[r][1] * phi[1] + pm[r][2] * phi[2] for r in range(3)]
        s = lam + phi[0] * ph[0] + phi[1] * ph[1] + phi[2] * ph[2]
        err = y - (th[0] * phi[0] + th[1] * phi[1] + th[2] * phi[2])
        k = [c / s for c in ph]
        new_th = [th[r] + k[r] * err for r in range(3)]
        new_p = [[(pm[r][c] - k[r] * ph[c]) / lam for c in range(3)] for r in range(3)]
        flat = sum(new_th) + sum(sum(row) for row in new_p)
        if not math.isfinite(flat) or new_p[0][0] > 4.0 * self._prior2:
            self.rejected += 1
            self.restart()
            return
        self.theta, self.P = new_th, new_p
        self.used += 1

    @property
    def ratio(self) -> float:
        """The fitted force per amp over the model's; nan until the fit is confident."""
        if not (self.used >= MIN_SAMPLES and self.P[0][0] < self._conf2):
            return math.nan
        return self.theta[0] / self.model.force_per_amp


__all__ = ["RING", "KtCheck", "KtCheckParams"]
