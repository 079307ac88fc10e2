"""Issue 13, fourth pass: is the paper's PID stable on a drive without back-EMF damping?

A linear loop analysis, not the plant: the two-mass drive (the rotor reflected to the
probe, 0.377 kg; the GT2 belt, k_b 2013.8 N/m, c_b; the 0.30 kg probe; the tissue's
small-signal stiffness at each target and a Kelvin-Voigt damper lambda * F, the
Hunt-Crossley law linearised), a rigid frame, the FT300 reading contact + m_p * a through
its 50 Hz first-order filter and a pure delay T (8th-order Pade), the paper's PID at
142.8 Hz with its derivative as the 7 ms backward difference (~ s / (1 + s dt / 2)).

The rotor's damping is b0 (bearings, iron, grease) plus the back-EMF damping b_v that the
drive leaves: with a current loop of bandwidth wc (PI, zero on the R/L pole),
i = i_ref * wc / (s + wc) - e * s / ((R + L s)(s + wc)), so the back-EMF torque is a
*high-pass* damper b_v * s / (s + wc) (R/L = 2730 rad/s >> wc). ``wc = None``: voltage
drive (b_v at every frequency, the paper's b_m).

Prints the rightmost closed-loop pole (growth rate 1/s, frequency Hz): positive = the loop
rings up. Usage: python docs/looplinear.py (numpy only; a second or two).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import polynomial as poly

Poly = np.ndarray
#: target N -> (kp A/N, ki A/(N s), kd A s/N, tissue small-signal stiffness N/m, relaxed)
GAINS: dict[float, tuple[float, float, float, float]] = {
    2.5: (0.629, 8.85, 0.015, 560.0), 5.0: (0.529, 12.85, 0.015, 710.0),
    10.0: (0.429, 8.85, 0.015, 1120.0), 15.0: (0.429, 8.85, 0.015, 1280.0)}
REFLECT = (6.0 / 0.04825) ** 2  # (N / r)^2: motor-shaft damping -> N s/m at the probe
FORCE_PER_AMP = 9.70  # N K_t / r
ROTOR_KG, PROBE_KG, BELT_N_PER_M = 0.377, 0.30, 2013.8
DT = 1.0 / 142.8


def pade(delay: float, n: int = 8) -> tuple[Poly, Poly]:
    """e^(-s delay) as num/den (ascending coefficients)."""
    c = [math.factorial(2 * n - k) * math.factorial(n)
         / (math.factorial(2 * n) * math.factorial(k) * math.factorial(n - k))
         for k in range(n + 1)]
    return (np.array([c[k] * (-delay) ** k for k in range(n + 1)]),
            np.array([c[k] * delay ** k for k in range(n + 1)]))


def drive(target: float, b0: float, bv: float, wc: float | None, cb: float,
          lam: float, inertia: bool) -> tuple[Poly, Poly]:
    """Measured force / motor force (at the probe) as num/den."""
    kt = GAINS[target][3]
    ct = lam * target
    w = np.array([wc, 1.0]) if wc else np.array([1.0])
    belt = np.array([BELT_N_PER_M, cb])
    a11: Poly = poly.polyadd(poly.polymul(np.array([0.0, b0 * REFLECT, ROTOR_KG]), w),
                       poly.polymul(belt, w))
    a11 = poly.polyadd(a11, np.array([0.0, 0.0, bv * REFLECT]) if wc
                       else np.array([0.0, bv * REFLECT]))
    a22 = np.array([BELT_N_PER_M + kt, cb + ct, PROBE_KG])
    det = poly.polysub(poly.polymul(a11, a22), poly.polymul(poly.polymul(belt, w), belt))
    meas = np.array([kt, ct, PROBE_KG if inertia else 0.0])
    return poly.polymul(poly.polymul(meas, belt), w), det


def rightmost(target: float, *, b0: float = 0.0, bv: float = 0.0, wc: float | None = None,
              cb: float = 3.0, lam: float = 1.0, delay: float = 0.018, inertia: bool = True,
              kp_scale: float = 1.0, kd_scale: float = 1.0) -> tuple[float, float]:
    """(growth rate 1/s, frequency Hz) of the closed loop's rightmost pole."""
    kp, ki, kd, _ = GAINS[target]
    gn, gd = drive(target, b0, bv, wc, cb, lam, inertia)
    half = np.array([1.0, DT / 2])
    cn = FORCE_PER_AMP * poly.polyadd(poly.polymul(np.array([ki, kp * kp_scale]), half),
                                      np.array([0.0, 0.0, kd * kd_scale]))
    cd = poly.polymul(np.array([0.0, 1.0]), half)
    dn, dd = pade(delay)
    lag = np.array([1.0, 1.0 / (2 * math.pi * 50.0)])
    num = poly.polymul(poly.polymul(cn, gn), dn)
    den = poly.polymul(poly.polymul(poly.polymul(cd, gd), dd), lag)
    roots = poly.polyroots(poly.polyadd(den, num))
    roots = roots[np.abs(roots) > 1e-6]  # the integrator's cancelled pole at 0 (ki = 0)
    z = max(roots, key=lambda q: q.real)
    return float(z.real), float(abs(z.imag) / (2 * math.pi))


def _fmt(z: tuple[float, float]) -> str:
    return f"{z[0]:+6.1f}/s @{z[1]:5.1f} Hz"


def main() -> None:
    print("voltage drive, b_m (Nm s/rad) by target 2.5 / 5 / 10 / 15 N:")
    for bv in (0.03, 0.025, 0.02, 0.01):
        print(f"  b_m {bv:<6}", "  ".join(_fmt(rightmost(t, bv=bv)) for t in GAINS))
    print("bearing damping b0 only, 5 N: relative damping (lambda s/m, c_b N s/m):")
    for b0 in (1e-4, 5e-4, 2e-3):
        for lam, cb in ((1, 3), (3, 3), (3, 10), (10, 10), (30, 10)):
            z = rightmost(5.0, b0=b0, lam=lam, cb=cb)
            bare = rightmost(5.0, b0=b0, lam=lam, cb=cb, inertia=False)
            print(f"  b0 {b0:<6} lambda {lam:<3} c_b {cb:<3} {_fmt(z)}   sensor without "
                  f"the probe's inertia: {_fmt(bare)}")
    print("back-EMF (0.034) behind a current loop of bandwidth f, b0 5e-4, by target:")
    for f in (800, 100, 30, 20, 10):
        print(f"  {f:>4} Hz  ", "  ".join(
            _fmt(rightmost(t, b0=5e-4, bv=0.034, wc=2 * math.pi * f)) for t in GAINS))
    print("b0 5e-4, 5 N, gains scaled (kp, kd):")
    for kps, kds in ((1, 0), (0.2, 0), (0.1, 0), (0.05, 0), (1, 1), (0.2, 1)):
        z = rightmost(5.0, b0=5e-4, kp_scale=kps, kd_scale=kds)
        print(f"  kp x{kps:<5} kd x{kds}: {_fmt(z)}")
    print("b0 5e-4, 5 N, FT path delay T (s):")
    for d in (0.002, 0.005, 0.010, 0.018):
        print(f"  T {d:<6} {_fmt(rightmost(5.0, b0=5e-4, delay=d))}")


if __name__ == "__main__":
    main()
