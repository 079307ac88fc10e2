"""The force estimator through filterpy's ``KalmanFilter``: the reference implementation.

:class:`ReferenceEstimator` is :class:`~.kalman.ForceEstimator` with its three linear
algebra steps done by filterpy (``predict``, ``update`` with the encoder's H and R, and
the FT300's lagged innovation as an ``update`` whose measurement is shifted so that
filterpy's innovation is the lagged one). Everything else (regimes, the lag, gating,
the outputs) is shared, so a test that runs both on the same data checks the hand-written
numpy of the control path against a library. filterpy loads scipy.stats: only import
this module where it is used (the tests and ``qdd bench loop --reference``).
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from .discrete import N_STATES, VP, E, Step, V
from .discrete import P as PP
from .kalman import ForceEstimator


class ReferenceEstimator(ForceEstimator):
    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        kf = KalmanFilter(dim_x=N_STATES, dim_z=2, dim_u=3)
        kf.H = np.zeros((2, N_STATES))
        kf.H[0, PP] = 1.0
        kf.H[1, self._iv] = 1.0
        kf.R = np.diag([self._r_pos, self._r_vel])
        h = np.zeros((1, N_STATES))
        h[0, E], h[0, V], h[0, VP] = self.k_belt, self.c_belt, -self.c_belt
        self._h_ft = h
        self.kf = kf

    def _load(self) -> KalmanFilter:
        self.kf.x = self.x.copy()
        self.kf.P = self.P.copy()
        return self.kf

    def _store(self) -> None:
        self.x[:] = self.kf.x
        self.P[:] = self.kf.P

    def _predict(self, s: Step) -> None:
        self._load().predict(u=self._u.copy(), B=np.array(s.bd), F=np.array(s.f),
                             Q=np.array(s.q))
        self._store()

    def _correct_encoder(self, position_m: float, velocity_m_s: float) -> None:
        self._load().update(np.array([[position_m], [velocity_m_s]]))
        self._store()

    def _correct_ft(self, y: float) -> None:
        kf = self._load()
        z = y + float((self._h_ft @ kf.x)[0, 0])  # filterpy's innovation is then y
        kf.update(np.array([[z]]), R=np.array([[self._r_ft]]), H=self._h_ft)
        self._store()


__all__ = ["ReferenceEstimator"]
