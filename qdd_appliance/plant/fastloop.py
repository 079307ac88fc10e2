"""The plant's fast loop: :meth:`.physics.Physics.substep` (the reference) on local variables.

The same operations in the same order as the reference substep, on locals, with the
firmware's held current, breathing and the FT300's low-pass inlined and the tissue's
and the platform's steps run on copies of their state (:meth:`.tissue.Tissue.stepper`,
:meth:`.platform.Platform.stepper`), written back when the loop stops.
``tests/test_plant_physics_fastloop.py`` holds the two to the same bits. Where a Stribeck term
cannot change a bit (the body moves fast enough that the stiction excess times
e^-(v/vs)^2 is below half an ulp of 1: :func:`stribeck_skip`) it is not computed.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from .disturbance import Breathing
from .fastparts import constants, frame, stribeck_skip

if TYPE_CHECKING:
    from .physics import Physics, PlantState

#: the firmware's thermal thresholds (firmware.DERATE_START_C, TRIP_C; firmware imports the
#: physics): below both, its current mode holds its command
DERATE_C = 85.0
TRIP_C = 100.0


class Firmware(Protocol):
    """What the fast loop needs of the firmware emulator (``firmware.FirmwareEmulator``)."""

    velocity_out: float
    last_command_t: float
    speed_alpha: float
    timeout_s: float
    gear: float

    def held_current(self) -> float | None: ...


class FilterSink(Protocol):
    """What the fast loop feeds: the FT300 model's internal low-pass (``Ft300Model``)."""

    filtered_n: float | None

    def filter_alpha(self, h: float) -> float: ...


class Parts(NamedTuple):
    """The fast loop's pieces for one plant, built once (:func:`parts_of`)."""

    contact: Callable[[float, float, float], float]  # (reference, tip x, tip v) -> force
    load: Callable[[float], None]
    store: Callable[[], float]
    shaft: Callable[[float, float, float, float, float], float]
    disturbance: object  # the one the reference below was made for
    reference: tuple[Callable[[float], float] | None, tuple[float, float, float]]
    rail_skip: float  # the rail's Stribeck skip speed (m/s)
    compiled: Any  # fastkernel.pack's constants (None: no compiled loop for this plant)
    constants: tuple[float, ...]  # fastparts.constants (the frame's, which _loop calls)


def parts_of(ph: Physics) -> Parts:
    """``ph``'s fast-loop pieces (cached on it: their constants are the plant's)."""
    parts = ph.fast_parts
    if parts is None or parts.disturbance is not ph.disturbance:
        h, plat = ph.p.substep_s, ph.platform
        contact, load, store = (plat.stepper(h, ph.p.surface_m, ph.tissue) if plat is not None
                                else _ideal_source(ph))
        m1, vs = ph.p.stiction_ratio - 1.0, ph.p.stribeck_velocity_m_s
        kernel = sys.modules.get(f"{__package__}.fastkernel")  # loaded or not (physics.py)
        ph.fast_parts = parts = Parts(
            contact, load, store, _shaft(ph, m1), ph.disturbance, _reference_of(ph),
            vs * stribeck_skip(m1), kernel.pack(ph) if kernel is not None else None,
            constants(ph))
    return parts


def run_until(ph: Physics, t_end: float, t_event: float,
              current_ref: Callable[[PlantState], float], sensor: FilterSink | None = None,
              heat_c: float = 0.0, firmware: Firmware | None = None) -> int:
    """Substeps while ``t + h <= t_end`` (to 1e-12 s), stopping after the one that reaches
    ``t_event``; how many it took (:meth:`.physics.Physics.run_until` has the contract)."""
    s, h = ph.state, ph.p.substep_s
    limit_t = t_end + 1e-12
    if s.t + h > limit_t:
        return 0
    if ph.external is not None:
        return _reference(ph, limit_t, t_event, current_ref, sensor, heat_c)
    parts = ph.fast_parts
    if parts is None or parts.disturbance is not ph.disturbance:
        parts = parts_of(ph)
    filt = sensor.filtered_n if sensor is not None else None
    f_alpha = sensor.filter_alpha(h) if sensor is not None else -1.0
    done = 0
    if parts.compiled is not None and firmware is not None:
        held = firmware.held_current()
        if held is not None:  # the compiled loop, while it can (fastkernel.py)
            from .fastkernel import run

            done, finished, filt = run(ph, parts.compiled, limit_t, t_event, held, firmware,
                                       filt, f_alpha, heat_c)
            if sensor is not None:
                sensor.filtered_n = filt
            if finished or s.t + h > limit_t:
                return done
    parts.load(s.contact_n)
    n, filt, values, hold, fw_vel = _loop(ph, limit_t, t_event, current_ref, firmware, parts,
                                          (filt, f_alpha, heat_c))
    if not n:
        return done
    _store(s, values)
    s.surface_m = parts.store()
    if hold is not None and firmware is not None:
        firmware.velocity_out = fw_vel
    if ph.platform is not None:
        s.platform_error_m = ph.platform.tracking_error_m
    if sensor is not None:
        sensor.filtered_n = filt
    return done + n


def _reference(ph: Physics, limit_t: float, t_event: float,
               current_ref: Callable[[PlantState], float], sensor: FilterSink | None,
               heat_c: float) -> int:
    """With an external force (a bench fixture, which reads the whole state): the
    reference substep, then the board's extra heat and the sensor's low-pass."""
    s, h = ph.state, ph.p.substep_s
    n = 0
    while s.t + h <= limit_t:
        ph.substep(h, current_ref(s))
        s.board_c += heat_c
        if sensor is not None:
            fl = sensor.filtered_n
            sensor.filtered_n = s.sensor_n if fl is None else (
                fl + (s.sensor_n - fl) * sensor.filter_alpha(h))
        n += 1
        if s.t >= t_event:
            break
    return n


def _ideal_source(ph: Physics) -> tuple[Callable[[float, float, float], float],
                                        Callable[[float], None], Callable[[], float]]:
    """The surface as an ideal position source (no platform): the disturbance itself,
    its speed by a small central difference (as :meth:`.physics.Physics.surface` does),
    and the tissue's reference step. Called with the plant's time as the reference."""
    disturbance, surface0, tissue, h = ph.disturbance, ph.p.surface_m, ph.tissue, ph.p.substep_s
    surface = ph.state.surface_m

    def contact(t: float, x_m: float, v_m: float) -> float:
        nonlocal surface
        sdot = -(disturbance(t + 1e-4) - disturbance(t - 1e-4)) / (2 * 1e-4)
        surface = surface0 - disturbance(t)
        return tissue.step(h, x_m - surface, v_m - sdot)

    def store() -> float:
        return surface

    return contact, _nothing, store


def _nothing(_contact_n: float) -> None:
    pass


def _reference_of(ph: Physics) -> tuple[Callable[[float], float] | None,
                                       tuple[float, float, float]]:
    """What the surface follows, as (a callable, breathing's constants): breathing inlined
    in the loop (the same operations as ``Breathing.__call__``), any other disturbance
    called; with no platform the ideal source is handed the time itself."""
    d = ph.disturbance
    if ph.platform is None:
        return _same, (0.0, 0.0, 0.0)
    if type(d) is Breathing:
        return None, (d.amplitude_m, d.angular_rate, d.start_s)
    return d, (0.0, 0.0, 0.0)


def _same(t: float) -> float:
    return t


def _shaft(ph: Physics, m1: float) -> Callable[[float, float, float, float, float], float]:
    """The motor shaft's new rate: electromagnetic torque with ripple, the belt, damping,
    cogging, and the gear's friction growing with the belt's load (an implicit impulse)."""
    (k, kt_em, rip, rip_n, b_gear, cog, cog_n, j_rotor, h_over_j, tau_c, mu_load,
     vs) = ph.motor_consts
    h, sin, exp, vs_skip = ph.p.substep_s, math.sin, math.exp, vs * stribeck_skip(m1)

    def shaft(i: float, theta: float, omega: float, f_belt: float, f_spring: float) -> float:
        tau_em = kt_em * i
        if rip:
            tau_em *= 1.0 + rip * sin(rip_n * theta)
        tau = tau_em - k * f_belt - b_gear * omega
        if cog:
            tau -= cog * sin(cog_n * theta)
        w = omega + h * tau / j_rotor
        speed = omega if omega >= 0.0 else -omega
        fr = tau_c + mu_load * (f_spring if f_spring >= 0.0 else -f_spring)
        if speed < vs_skip:
            fr *= 1.0 + m1 * exp(-(speed / vs) ** 2)
        dv = h_over_j * fr
        return w - dv if w > dv else (w + dv if w < -dv else 0.0)

    return shaft


def _ask(fw: Firmware | None, hold: float | None, fw_vel: float, s: PlantState,
         current_ref: Callable[[PlantState], float], now: tuple[float, ...]) -> float:
    """The firmware's own current reference (no held current, or no longer one): from here
    on it decides, substep by substep, on a state whose time, angles, current and
    temperatures are now (``now``); its speed filter takes over from the loop's."""
    if hold is not None and fw is not None:
        fw.velocity_out = fw_vel
    s.t, s.theta, s.omega, s.current_a, s.winding_c, s.board_c = now
    return current_ref(s)


def _loop(ph: Physics, limit_t: float, t_event: float,
          current_ref: Callable[[PlantState], float], fw: Firmware | None, parts: Parts,
          lowpass: tuple[float | None, float, float]) -> tuple[int, float | None, tuple[float, ...],
                                                                float | None, float]:
    (k, alpha_i, knee_m, k1, c_belt, fg, travel, c_rail, h_over_m, m_p, rail_c, mu_rail, vs_rail,
     m1, _, _, _, r_phase, amb, r_w_th, c_w_th, r_loss, r_b_th, c_b_th) = ph.consts
    s, h, sin, exp = ph.state, ph.p.substep_s, math.sin, math.exp
    contact_at, shaft = parts.contact, parts.shaft
    kc = parts.constants
    (d_call, (br_amp, br_w, br_start)), (filt, f_alpha, heat_c) = parts.reference, lowpass
    hold, fw_vel, fw_alpha, fw_gear, fw_last, fw_timeout = _held(fw)
    (t, theta, omega, x, v, slip, i, wc, bc, body_m, body_v, body_accel, contact, f_belt, f_stop,
     accel, sensor_n) = _unpack(s)
    vs_rail_skip, n, base, base_v = parts.rail_skip, 0, ph.base_offset_m, ph.base_speed_m_s
    while t + h <= limit_t:
        if hold is None or (fw_timeout and t - fw_last > fw_timeout) or wc > TRIP_C or (
                bc > DERATE_C):  # the firmware decides from here on
            i_ref, hold = _ask(fw, hold, fw_vel, s, current_ref, (t, theta, omega, i, wc, bc)), None
        else:  # it holds its current: its speed filter runs here
            fw_vel += (omega / fw_gear - fw_vel) * fw_alpha
            i_ref = hold
        i += (i_ref - i) * alpha_i
        stretch = k * theta - x - slip  # the belt (the tensioner's knee, the teeth jumping)
        if -knee_m <= stretch <= knee_m:
            f_spring = k1 * stretch
        else:
            f_spring, jump = ph.beyond_knee(stretch)
            slip += jump
        f_belt = f_spring + c_belt * (k * omega - v)
        f_contact = contact_at(d_call(t) if d_call is not None else (
            0.0 if t < br_start else br_amp * sin(br_w * (t - br_start))), x + body_m + base,
            v + body_v + base_v)
        f_stop = 0.0 if 0.0 <= x <= travel else ph.endstop(x, v)
        w_new = shaft(i, theta, omega, f_belt, f_spring)
        rail_drag = c_rail * v  # the probe on the moving body, with its rail's friction
        v_free = v + h * ((f_belt - f_contact + fg + f_stop - rail_drag) / m_p - body_accel)
        speed, coulomb = (v if v >= 0.0 else -v), rail_c + mu_rail * f_contact  # contact's moment
        dv = h_over_m * coulomb if speed > vs_rail_skip else h_over_m * (
            coulomb * (1.0 + m1 * exp(-(speed / vs_rail) ** 2)))
        v_new = v_free - dv if v_free > dv else (v_free + dv if v_free < -dv else 0.0)
        accel = (v_new - v) / h
        # the body on its PLA frame carries the carriage's reactions (fastparts.frame)
        body_accel, body_v, body_m, sensor_n = frame(
            kc, body_accel, body_v, body_m, f_belt + f_stop - rail_drag, v_new - v_free,
            f_contact, accel)
        theta, x, omega, v, contact = theta + h * w_new, x + h * v_new, w_new, v_new, f_contact
        r_w = r_phase * (1.0 + 0.00393 * (wc - 25.0))  # copper loss, R rising with temperature
        wc += h * (1.5 * i * i * r_w - (wc - amb) / r_w_th) / c_w_th
        bc = bc + h * (i * i * r_loss - (bc - amb) / r_b_th) / c_b_th + heat_c
        t, n = t + h, n + 1
        if f_alpha >= 0.0:
            filt = sensor_n if filt is None else filt + (sensor_n - filt) * f_alpha
        if t >= t_event:
            break
    return n, filt, (t, theta, omega, x, v, slip, i, wc, bc, body_m, body_v, body_accel,
                     contact, f_belt, f_stop, accel, sensor_n), hold, fw_vel


def _held(fw: Firmware | None) -> tuple[float | None, float, float, float, float, float]:
    """The firmware's held current (None: ask it every substep), its speed filter, its
    last command's time and its command timeout."""
    if fw is None:
        return None, 0.0, 0.0, 1.0, 0.0, 0.0
    return (fw.held_current(), fw.velocity_out, fw.speed_alpha, fw.gear, fw.last_command_t,
            fw.timeout_s)


def _unpack(s: PlantState) -> tuple[float, ...]:
    return (s.t, s.theta, s.omega, s.x, s.v, s.slip_m, s.current_a, s.winding_c, s.board_c,
            s.body_m, s.body_v, s.body_accel, s.contact_n, s.belt_n, s.endstop_n, s.accel,
            s.sensor_n)


def _store(s: PlantState, values: tuple[float, ...]) -> None:
    (s.t, s.theta, s.omega, s.x, s.v, s.slip_m, s.current_a, s.winding_c, s.board_c, s.body_m,
     s.body_v, s.body_accel, s.contact_n, s.belt_n, s.endstop_n, s.accel, s.sensor_n) = values
