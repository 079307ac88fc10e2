"""The pieces of the plant's fast loop that the compiled loop (:mod:`.fastkernel`) and the
Python loop (:mod:`.fastloop`, :meth:`.platform.Platform.stepper`) share, in plain Python:
the fast loop's constants, the platform's and the tissue's step, and the body on its frame.
The compiled loop compiles these same functions (numba), so one piece of code serves both
loops, and the Python loop runs without numba (tuples and lists where the kernel has
arrays).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from .disturbance import Breathing

if TYPE_CHECKING:
    from .physics import Physics

Seq = Any  # floats by index: a tuple or a list in Python, a float64 array compiled
# offsets into pack()'s constants: the physics' consts, its motor_consts, breathing's, the
# substep, the rail's and the shaft's Stribeck skip speeds
_MOTOR, _BREATH, _H, _RAIL_SKIP, _VS_SKIP = 24, 36, 39, 40, 41


def stribeck_skip(excess: float) -> float:
    """How many Stribeck speeds beyond which (1 + excess e^-(v/vs)^2) is exactly 1: where
    excess e^-x^2 is below 2^-55 (under half an ulp of 1, with a factor 2 to spare)."""
    return math.sqrt(max(0.0, 55.0 * math.log(2.0) + math.log(abs(excess)))) if excess else 0.0

def constants(ph: Physics) -> tuple[float, ...]:
    """``ph``'s fast-loop constants, as :func:`frame` and the compiled loop read them: its
    consts, its motor_consts, breathing's (no motion: breathing that never starts, exactly
    0.0 as NoMotion gives; another disturbance: the same, unused), the substep, the rail's
    and the shaft's Stribeck skip speeds."""
    p, d = ph.p, ph.disturbance
    m1, vs = p.stiction_ratio - 1.0, p.stribeck_velocity_m_s
    br = ((d.amplitude_m, d.angular_rate, d.start_s) if type(d) is Breathing
          else (0.0, 0.0, math.inf))
    return (*ph.consts, *ph.motor_consts, *br, p.substep_s, vs * stribeck_skip(m1),
            ph.motor_consts[-1] * stribeck_skip(m1))


def contact(pc: Seq, ps: Any, ref: float, x_m: float, v_m: float) -> float:
    """The platform's and the tissue's step (:meth:`.platform.Platform.step`,
    :meth:`.tissue.Tissue.step`: the same operations, bit for bit) with the constants
    ``pc`` (``Platform.kernel_consts``) on the state ``ps`` (the screw's angle and rate,
    its loop's integral, current and last reference, the mount's sag and its rate, the
    tissue's relaxing force and last elastic force, the contact force, the surface); the
    tissue's force on a probe tip at ``x_m`` moving at ``v_m``. ``ps`` is a list in Python,
    an array compiled."""
    (mpr, kp, kd, ki, lim, ke, supply, r, gear, stage_n, loss, drag, kt, j, k_m, c_m, m_s,
     t_k, t_n, t_b, t_k0b, t_lam, t_g, t_1mg, t_decay, h, surface0, h_mpr) = pc
    phi, omega, integ, _, ref0, sag, sag_rate, relax, fe_prev, pushed, _ = ps
    err = ref / mpr - phi
    integ += err * h
    i = kp * err + kd * ((ref - ref0) / h_mpr - omega) + ki * integ
    i = max(-lim, min(lim, i))
    if i * omega > 0.0:  # driving with the motion: the back-EMF leaves less headroom
        headroom = max(0.0, (supply - abs(ke * omega * gear)) / r)
        i = math.copysign(min(abs(i), headroom), i)
    axial = (stage_n + pushed) * mpr  # what the nut lifts, as a torque
    dv = h * (abs(axial) * loss + drag) / j
    w = omega + h * (kt * i - axial) / j
    omega = w - dv if w > dv else (w + dv if w < -dv else 0.0)  # self-locking
    phi += h * omega
    sag_rate += h * ((pushed - k_m * sag - c_m * sag_rate) / m_s)
    sag += h * sag_rate
    surface = surface0 - (phi * mpr - sag)
    depth = x_m - surface  # the tissue on the stage
    if depth <= 0.0:
        relax, fe_prev, pushed = (relax + t_g * (0.0 - fe_prev)) * t_decay, 0.0, 0.0
    else:
        fe = t_k0b * math.expm1(t_b * depth) if t_b > 0.0 else t_k * depth ** t_n
        relax = (relax + t_g * (fe - fe_prev)) * t_decay
        fe_prev = fe
        fc = t_1mg * fe + relax + t_lam * fe * (v_m + (omega * mpr - sag_rate))
        pushed = fc if fc > 0.0 else 0.0
    ps[:] = (phi, omega, integ, i, ref, sag, sag_rate, relax, fe_prev, pushed, surface)
    return float(pushed)


def frame(c: Seq, body_accel: float, body_v: float, body_m: float, forces: float, dv: float,
          f_contact: float, accel: float) -> tuple[float, float, float, float]:
    """The body (motor, pulley, rails) on its PLA frame a substep on, carrying the
    carriage's reactions (its ``forces`` and the rail friction's impulse ``dv``): (its
    acceleration, speed and place, and the flange force the FT300 reads). A rigid frame
    (no stiffness): the body stands, and the FT300 reads the contact force and the probe's
    inertia. (``c``: :func:`constants`.)"""
    kf, cf, m_body, fg, m_p, h = c[14], c[15], c[16], c[5], c[9], c[_H]
    if not kf:
        return body_accel, body_v, body_m, f_contact + m_p * accel
    spring = -kf * body_m - cf * body_v
    body_accel = (spring - (forces + m_p * dv / h)) / m_body
    body_v += h * body_accel
    return body_accel, body_v, body_m + h * body_v, spring + fg


__all__ = ["Seq", "constants", "contact", "frame", "stribeck_skip"]
