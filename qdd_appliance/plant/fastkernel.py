"""The plant's fast loop compiled (numba), for its common case: the tissue on the platform,
the firmware holding its current, the belt below its knee and the probe between its end
stops.

:func:`substeps` is :func:`.fastloop._loop` with the shaft, the rail and the thermal step
compiled here, and the platform's and the tissue's step and the body on its frame compiled
from :mod:`.fastparts` (the same functions the Python loop runs): the same operations in
the same order, on float64 scalars, so it agrees with the reference substep bit for bit
(``tests/test_plant_physics_fastloop.py`` runs both). Breathing and no motion are inlined;
any other disturbance is evaluated in Python at each substep's time first
(:func:`references`). Before each substep it checks the cases it leaves to the Python loop
(the firmware deciding again: a timeout or a thermal limit; the belt past its knee; an end
stop) and returns before touching anything, so the Python loop takes up from there. The
constants are packed once per plant (:func:`pack`), the state in and out on every run
(:func:`load`, :func:`store`).

A plant uses it only where numba is already loaded when the plant is built (an estimator in
the process: a lockstep rig, a bench, the tests; the plant's own process loads it first),
and this module is then imported by :class:`.physics.Physics`, never in a run. Elsewhere
(``qdd safe-stop`` and ``qdd status`` on the sim) the Python loop runs, and numba is never
loaded.
Compiled when imported (``qdd_appliance/jit.py``: the argument types are declared), from
the on-disk cache after the first process.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..jit import F2, F4, N2, R1, W1, A, F, kernel
from . import fastparts
from .disturbance import Breathing, NoMotion
from .fastloop import DERATE_C, TRIP_C
from .fastparts import _BREATH, _H, _MOTOR, _RAIL_SKIP, _VS_SKIP

if TYPE_CHECKING:
    from .fastloop import Firmware
    from .physics import Physics

class Packed(NamedTuple):
    """A plant's constants for :func:`substeps` (both read-only), and its disturbance
    when the kernel does not inline it."""

    c: np.ndarray  # the physics', the motor's, breathing's and the skip speeds
    pc: np.ndarray  # the platform's and the tissue's (Platform.kernel_consts)
    reference: Callable[[float], float] | None  # None: breathing or no motion, inlined


def constants(ph: Physics) -> np.ndarray:
    """:func:`.fastparts.constants` as the kernels take them (read-only)."""
    c = np.array(fastparts.constants(ph), dtype=np.float64)
    c.flags.writeable = False
    return c


def pack(ph: Physics) -> Packed | None:
    """``ph``'s constants for :func:`substeps`, or None if the compiled loop cannot run it
    (no platform: the tissue is then an ideal position source)."""
    plat, d = ph.platform, ph.disturbance
    if plat is None:
        return None
    p = ph.p
    return Packed(constants(ph), platform_consts(
        plat.kernel_consts(p.substep_s, p.surface_m, ph.tissue)),
        None if type(d) in (Breathing, NoMotion) else d)


def references(call: Callable[[float], float], t: float, h: float, limit_t: float,
               t_event: float) -> np.ndarray:
    """The disturbance at each substep's start that :func:`substeps` may take from ``t``
    (the same sums of ``h``, so the same times to the bit)."""
    refs = []
    while t + h <= limit_t:
        refs.append(call(t))
        t += h
        if t >= t_event:
            break
    return np.array(refs, dtype=np.float64)


def load(ph: Physics, filt: float | None, fw_vel: float) -> tuple[np.ndarray, np.ndarray]:
    """The states :func:`substeps` runs on: the plant's (with the low-pass and the speed
    filter), and the platform's and the tissue's (:func:`contact`'s)."""
    s, plat, tissue = ph.state, ph.platform, ph.tissue
    assert plat is not None
    return np.array((
        s.t, s.theta, s.omega, s.x, s.v, s.slip_m, s.current_a, s.winding_c, s.board_c,
        s.body_m, s.body_v, s.body_accel, s.contact_n, s.belt_n, s.endstop_n, s.accel,
        s.sensor_n, 0.0 if filt is None else filt, 0.0 if filt is None else 1.0, fw_vel)), \
        np.array((plat.phi, plat.omega, plat.integral, plat.current_a, plat.ref_prev_m,
                  plat.sag_m, plat.sag_rate, tissue.relax_n, tissue.elastic_prev_n,
                  s.contact_n, s.surface_m))


def store(ph: Physics, v: list[float], w: list[float]) -> tuple[float | None, float]:
    """Write :func:`substeps`' states back (as lists); the low-pass's and the speed
    filter's outputs."""
    s, plat, tissue = ph.state, ph.platform, ph.tissue
    assert plat is not None
    (s.t, s.theta, s.omega, s.x, s.v, s.slip_m, s.current_a, s.winding_c, s.board_c, s.body_m,
     s.body_v, s.body_accel, s.contact_n, s.belt_n, s.endstop_n, s.accel, s.sensor_n, filt,
     has_filt, fw_vel) = v
    (plat.phi, plat.omega, plat.integral, plat.current_a, plat.ref_prev_m, plat.sag_m,
     plat.sag_rate, tissue.relax_n, tissue.elastic_prev_n, _, s.surface_m) = w
    s.platform_error_m = plat.tracking_error_m
    return (filt if has_filt else None), fw_vel


def run(ph: Physics, k: Packed, limit_t: float, t_event: float, hold: float,
        fw: Firmware, filt: float | None, f_alpha: float,
        heat_c: float) -> tuple[int, bool, float | None]:
    """Substeps as :func:`.fastloop.run_until` would take them, while this loop can: how
    many, whether it is done (False: the Python loop goes on from the state left), and
    the low-pass's output."""
    st, ps = load(ph, filt, fw.velocity_out)
    refs = _NO_REFS if k.reference is None else references(
        k.reference, ph.state.t, ph.p.substep_s, limit_t, t_event)
    n, done = substeps(k.c, k.pc, st, ps, limit_t, t_event, hold, np.array((
        fw.speed_alpha, fw.gear, fw.last_command_t, fw.timeout_s, f_alpha, ph.base_offset_m,
        ph.base_speed_m_s)), heat_c, refs)
    if n:
        filt, fw.velocity_out = store(ph, st.tolist(), ps.tolist())
    return n, bool(done), filt


_NO_REFS = np.zeros(0)  # breathing or no motion: inlined



def platform_consts(values: tuple[float, ...]) -> np.ndarray:
    """:meth:`.platform.Platform.kernel_consts` as :func:`contact` takes them."""
    pc = np.array(values, dtype=np.float64)
    pc.flags.writeable = False
    return pc


#: the platform's and the tissue's step (:func:`.fastparts.contact`), compiled
contact = kernel(F(R1, W1, F, F, F))(fastparts.contact)


@kernel(F(R1, F, F, F, F, F))
def _shaft(c: A, i: float, theta: float, omega: float, f_belt: float,
           f_spring: float) -> float:  # pragma: no cover
    """The motor shaft's new rate (fastloop._shaft)."""
    (k, kt_em, rip, rip_n, b_gear, cog, cog_n, j_rotor, h_over_j, tau_c, mu_load,
     vs) = c[_MOTOR:_MOTOR + 12]
    m1 = c[13]
    tau_em = kt_em * i
    if rip:
        tau_em *= 1.0 + rip * math.sin(rip_n * theta)
    tau = tau_em - k * f_belt - b_gear * omega
    if cog:
        tau -= cog * math.sin(cog_n * theta)
    w = omega + c[_H] * tau / j_rotor
    speed = omega if omega >= 0.0 else -omega
    fr = tau_c + mu_load * (f_spring if f_spring >= 0.0 else -f_spring)
    if speed < c[_VS_SKIP]:
        fr *= 1.0 + m1 * math.exp(-(speed / vs) ** 2)
    dv = h_over_j * fr
    return w - dv if w > dv else (w + dv if w < -dv else 0.0)


@kernel(F(R1, F, F, F))
def _rail(c: A, v: float, v_free: float, f_contact: float) -> float:  # pragma: no cover
    """The probe's new speed: its rail's friction (growing with the contact force's moment)
    as an impulse that can stop it but never reverse it."""
    h_over_m, rail_c, mu_rail, vs_rail, m1 = c[8], c[10], c[11], c[12], c[13]
    speed, coulomb = (v if v >= 0.0 else -v), rail_c + mu_rail * f_contact
    dv = h_over_m * coulomb if speed > c[_RAIL_SKIP] else h_over_m * (
        coulomb * (1.0 + m1 * math.exp(-(speed / vs_rail) ** 2)))
    return float(v_free - dv if v_free > dv else (v_free + dv if v_free < -dv else 0.0))


@kernel(F2(R1, F, F, F, F))
def _thermal(c: A, i: float, wc: float, bc: float,
             heat_c: float) -> tuple[float, float]:  # pragma: no cover
    """The winding's and the board's temperatures a substep on (copper loss with R rising
    with temperature; the board's loss and its extra heat)."""
    h = c[_H]
    r_phase, amb, r_w_th, c_w_th, r_loss, r_b_th, c_b_th = c[17:24]
    r_w = r_phase * (1.0 + 0.00393 * (wc - 25.0))
    wc += h * (1.5 * i * i * r_w - (wc - amb) / r_w_th) / c_w_th
    return wc, bc + h * (i * i * r_loss - (bc - amb) / r_b_th) / c_b_th + heat_c


#: the body on its frame (:func:`.fastparts.frame`), compiled
frame = kernel(F4(R1, F, F, F, F, F, F, F))(fastparts.frame)


@kernel(N2(R1, R1, W1, W1, F, F, F, R1, F, R1))
def substeps(c: A, pc: A, st: A, ps: A, limit_t: float, t_event: float, hold: float, fw: A,
             heat_c: float, refs: A) -> tuple[int, int]:  # pragma: no cover
    """The substeps (module doc) on ``st`` and the platform's ``ps`` (:func:`load`) with
    the constants ``c`` and the platform's ``pc`` (:func:`pack`), and ``fw`` = (the
    firmware's speed filter's alpha, its gear, its last command's time, its timeout, the
    low-pass's alpha, the base's offset and speed); (how many, 1 if done or 0 if the
    Python loop must go on)."""
    k, alpha_i, knee_m, k1, c_belt, fg, travel, c_rail, _, m_p = c[:10]
    fw_alpha, fw_gear, fw_last, fw_timeout, f_alpha, base, base_v = fw[:7]
    br_amp, br_w, br_start, h = c[_BREATH:_BREATH + 4]
    (t, theta, omega, x, v, slip, i, wc, bc, body_m, body_v, body_accel, contact_n, f_belt,
     f_stop, accel, sensor_n) = st[:17]
    filt, has_filt, fw_vel = st[17:20]
    n, done, given = 0, 1, refs.shape[0] > 0
    while t + h <= limit_t:
        stretch = k * theta - x - slip
        if ((fw_timeout != 0.0 and t - fw_last > fw_timeout) or wc > TRIP_C or bc > DERATE_C
                or not -knee_m <= stretch <= knee_m or not 0.0 <= x <= travel):
            done = 0  # the firmware decides, the knee, an end stop: the Python loop's
            break
        fw_vel += (omega / fw_gear - fw_vel) * fw_alpha
        i += (hold - i) * alpha_i
        f_spring = k1 * stretch
        f_belt = f_spring + c_belt * (k * omega - v)
        ref = refs[n] if given else (
            0.0 if t < br_start else br_amp * math.sin(br_w * (t - br_start)))
        f_contact = contact(pc, ps, ref, x + body_m + base, v + body_v + base_v)
        f_stop = 0.0
        w_new = _shaft(c, i, theta, omega, f_belt, f_spring)
        rail_drag = c_rail * v
        v_free = v + h * ((f_belt - f_contact + fg + f_stop - rail_drag) / m_p - body_accel)
        v_new = _rail(c, v, v_free, f_contact)
        accel = (v_new - v) / h
        body_accel, body_v, body_m, sensor_n = frame(
            c, body_accel, body_v, body_m, f_belt + f_stop - rail_drag, v_new - v_free,
            f_contact, accel)
        theta, x, omega, v, contact_n = theta + h * w_new, x + h * v_new, w_new, v_new, f_contact
        wc, bc = _thermal(c, i, wc, bc, heat_c)
        t, n = t + h, n + 1
        if f_alpha >= 0.0:
            filt = sensor_n if has_filt == 0.0 else filt + (sensor_n - filt) * f_alpha
            has_filt = 1.0
        if t >= t_event:
            break
    st[:17] = (t, theta, omega, x, v, slip, i, wc, bc, body_m, body_v, body_accel, contact_n,
               f_belt, f_stop, accel, sensor_n)
    st[17:20] = (filt, has_filt, fw_vel)
    return n, done
