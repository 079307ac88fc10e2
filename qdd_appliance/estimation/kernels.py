"""The filter's linear algebra as compiled kernels (numba), for the control path.

Each kernel is one step of :mod:`.filtercore`, :mod:`.lagged` or :mod:`.kalman` that was
several small numpy calls (each about half a microsecond of dispatch on an 8x8 array) and
the scalar reads around them: the covariance's propagation, the encoder's gain and
correction, the FT300's scalar update, the split phase's prepared projection. They work
in place on the filter's preallocated float64 arrays (vectors flat, matrices 2-D, both
C-contiguous; a :class:`~.discrete.Step`'s arrays read-only) and allocate nothing.

The sums run in index order, not in BLAS's blocked order, so a result can differ from
numpy's in the last bits (the filterpy reference test holds them to 1e-9 N).

Compilation (``qdd_appliance/jit.py``): the argument types are declared, so each kernel
is compiled, or loaded from the on-disk cache, when this module is imported (by the
estimator's modules: an appliance's construction, long before its boot times the control
path), never in a tick. Only a process on a new install or a new numba compiles (seconds);
the others load the machine code (a few tenths of a second, most of it llvmlite's start).
"""

from __future__ import annotations

import numpy as np

from ..jit import F2, R1, R2, VOID, W1, W2, A, B, F, N
from ..jit import kernel as _jit
from .discrete import FC, VP, E, P, V


@_jit(VOID(R2, R2, R2, W2, W2))
def propagate(f: A, p: A, q: A, out: A, tmp: A) -> None:  # pragma: no cover
    """out = f p f^T + q, for a symmetric q (``tmp`` is scratch; ``out`` may be ``p``)."""
    n = p.shape[0]
    for i in range(n):
        for j in range(n):
            a = 0.0
            for k in range(n):
                a += f[i, k] * p[k, j]
            tmp[i, j] = a
    for i in range(n):  # the upper triangle, mirrored: the result is symmetric
        for j in range(i, n):
            a = 0.0
            for k in range(n):
                a += tmp[i, k] * f[j, k]
            out[i, j] = a + q[i, j]
    for i in range(1, n):
        for j in range(i):
            out[i, j] = out[j, i]


@_jit(VOID(R2, R1, W1))
def matvec(g: A, z: A, out: A) -> None:  # pragma: no cover
    """out = g z (``out`` may not overlap ``z``)."""
    for i in range(g.shape[0]):
        a = 0.0
        for j in range(g.shape[1]):
            a += g[i, j] * z[j]
        out[i] = a


@_jit(F(R2, N, R1))
def row_dot(g: A, row: int, z: A) -> float:  # pragma: no cover
    """g[row] . z"""
    a = 0.0
    for j in range(g.shape[1]):
        a += g[row, j] * z[j]
    return a


@_jit(VOID(R2, R1, W1, R2, W2, R2, W1, W2))
def predict(g: A, z: A, x: A, f: A, p: A, q: A, tx: A,
            tmp: A) -> None:  # pragma: no cover
    """x = g z (z = [x; u]), P = f P f^T + q, in place (``tx`` and ``tmp`` scratch)."""
    matvec(g, z, tx)
    x[:] = tx
    propagate(f, p, q, p, tmp)


@_jit(VOID(R2, N, F, F, W2, W2))
def encoder_gain(p: A, iv: int, r_pos: float, r_vel: float, ph: A,
                 k: A) -> None:  # pragma: no cover
    """The encoder's gain K (8x2, into ``k``) and P H^T (into ``ph``): H reads the
    position (state 0) and the status speed (state ``iv``); the 2x2 innovation covariance
    inverted in scalars."""
    pp, pv, vv = p[0, 0], p[0, iv], p[iv, iv]
    s00, s11 = pp + r_pos, vv + r_vel
    det = s00 * s11 - pv * pv
    i00, i01, i11 = s11 / det, -pv / det, s00 / det
    for r in range(p.shape[0]):
        a, b = p[r, 0], p[r, iv]
        ph[r, 0], ph[r, 1] = a, b
        k[r, 0] = a * i00 + b * i01
        k[r, 1] = a * i01 + b * i11


@_jit(VOID(W1, R2, F, F))
def correct_state(x: A, k: A, y0: float, y1: float) -> None:  # pragma: no cover
    """x += K [y0; y1]"""
    for r in range(x.shape[0]):
        x[r] += k[r, 0] * y0 + k[r, 1] * y1


@_jit(VOID(W2, R2, R2))
def downdate(p: A, k: A, ph: A) -> None:  # pragma: no cover
    """P -= K (P H^T)^T"""
    n = p.shape[0]
    for i in range(n):
        for j in range(n):
            p[i, j] -= k[i, 0] * ph[j, 0] + k[i, 1] * ph[j, 1]


@_jit(VOID(W1, W2, W2, W2, N, F, F, F, F))
def correct_encoder(x: A, p: A, k: A, ph: A, iv: int, r_pos: float, r_vel: float,
                    position_m: float, velocity_m_s: float) -> None:  # pragma: no cover
    """The encoder's Kalman update: gain, state, covariance."""
    encoder_gain(p, iv, r_pos, r_vel, ph, k)
    correct_state(x, k, position_m - x[0], velocity_m_s - x[iv])
    downdate(p, k, ph)


@_jit(VOID(W1, W2, R1, F, F, W1))
def correct_ft(x: A, p: A, h: A, r_ft: float, y: float,
               ph: A) -> None:  # pragma: no cover
    """The FT300's scalar update with innovation ``y``: k = P h / s, x += k y,
    P -= k (P h)^T (``ph`` scratch)."""
    n = p.shape[0]
    for i in range(n):
        a = 0.0
        for j in range(n):
            a += p[i, j] * h[j]
        ph[i] = a
    s = 0.0
    for i in range(n):
        s += h[i] * ph[i]
    inv = 1.0 / (s + r_ft)
    for i in range(n):
        ki = ph[i] * inv
        x[i] += ki * y
        for j in range(n):
            p[i, j] -= ki * ph[j]


@_jit(F2(R1, R2, F, F))
def sensor_prediction(x: A, p: A, kb: float, cb: float) -> tuple[float, float]:  # pragma: no cover
    """The FT300's belt-side force h x and its variance h P h^T, h having three terms: k_b
    on the stretch, c_b on the motor speed and -c_b on the probe speed."""
    fb = kb * x[E] + cb * (x[V] - x[VP])
    dv = p[V, V] + p[VP, VP] - 2.0 * p[V, VP]
    var = kb * kb * p[E, E] + cb * cb * dv + 2.0 * kb * cb * (p[E, V] - p[E, VP])
    return fb, var


@_jit(VOID(W1, W2, R2, R2, F, F, B, B))
def apply_pending(x: A, p: A, k: A, ph: A, y0: float, y1: float, do_x: bool,
                  do_p: bool) -> None:  # pragma: no cover
    """The split phase's waiting encoder correction: the state's, the covariance's."""
    if do_x:
        correct_state(x, k, y0, y1)
    if do_p:
        downdate(p, k, ph)


@_jit(VOID(R2, R2, R2, W2, W2, N, F, F, W2, W2))
def propagate_gain(f: A, p: A, q: A, pp: A, tmp: A, iv: int, r_pos: float,
                   r_vel: float, ph: A, k: A) -> None:  # pragma: no cover
    """The next tick's covariance (pp = f P f^T + q) and the encoder's gain for it."""
    propagate(f, p, q, pp, tmp)
    encoder_gain(pp, iv, r_pos, r_vel, ph, k)


@_jit(B(R2, R2, R1, F, F, F, R2, R2, N, F, F, W1))
def project(g6: A, g6x: A, xn: A, amps: float, u1: float, u2: float, k: A,
            pp: A, iv: int, q_fc: float, limit: float, out: A) -> bool:  # pragma: no cover
    """The split phase's prepared projection (kalman.ForceEstimator._prepare) into
    ``out`` (30 floats, in the order of its ``_proj``): b6 = g6 [xn; amps; u1; u2], the
    response m6 = g6x K (row by row), the encoder's predicted readings, the variances, the
    speeds' priors and gains, the friction inputs. True if the prediction is healthy
    (everything finite, the contact-force variance below ``limit``)."""
    n = xn.shape[0]
    for r in range(g6.shape[0]):
        a = 0.0
        for j in range(n):
            a += g6[r, j] * xn[j]
        a += g6[r, n] * amps
        a += g6[r, n + 1] * u1
        a += g6[r, n + 2] * u2
        out[r] = a
        m0 = m1 = 0.0
        for j in range(n):
            m0 += g6x[r, j] * k[j, 0]
            m1 += g6x[r, j] * k[j, 1]
        out[6 + 2 * r], out[7 + 2 * r] = m0, m1
    out[18], out[19] = xn[P], xn[iv]
    out[20] = pp[P, P] + pp[E, E] - 2.0 * pp[P, E]
    out[21] = pp[FC, FC] + q_fc
    out[22], out[23], out[24] = xn[V], k[V, 0], k[V, 1]
    out[25], out[26], out[27] = xn[VP], k[VP, 0], k[VP, 1]
    out[28], out[29] = u1, u2
    total = 0.0
    for r in range(out.shape[0]):
        total += out[r]
    for r in range(n):
        total += pp[r, r]
    return bool(np.isfinite(total)) and pp[FC, FC] < limit


__all__ = ["apply_pending", "correct_encoder", "correct_ft", "correct_state",
           "downdate", "encoder_gain", "matvec", "predict", "project", "propagate",
           "propagate_gain", "row_dot", "sensor_prediction"]
