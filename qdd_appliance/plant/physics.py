"""The end-effector's mechanics: the paper's four-state model plus what the real device has.

States: motor shaft angle and rate (theta, omega), probe position and velocity
(x, v), the belt slip offset, winding and board temperatures, and the actual
q-axis current (first-order current loop). Fixed substeps of ``substep_s``;
velocities are updated first (friction applied implicitly as an impulse that can
stop but never reverse a body, so stiction holds exactly), positions after
(semi-implicit Euler). docs/plant-model.md gives the stability argument.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from .disturbance import Breathing, Disturbance, NoMotion
from .params import PlantParams
from .platform import Platform
from .tissue import Tissue

#: the firmware's thermal thresholds (firmware.DERATE_START_C, TRIP_C; firmware imports this
#: module): below both, its current mode holds its command
DERATE_C = 85.0
TRIP_C = 100.0


@dataclass(slots=True)
class PlantState:
    t: float = 0.0
    theta: float = 0.0  # motor shaft angle (rad)
    omega: float = 0.0  # motor shaft rate (rad/s)
    x: float = 0.0  # probe position along the rail (m), 0 = retracted
    v: float = 0.0
    slip_m: float = 0.0  # accumulated belt slip (m)
    current_a: float = 0.0  # actual q-axis current
    winding_c: float = 25.0
    board_c: float = 25.0
    contact_n: float = 0.0  # tissue reaction on the probe (>= 0)
    belt_n: float = 0.0
    endstop_n: float = 0.0
    accel: float = 0.0  # probe acceleration, for the force sensor's inertial term
    surface_m: float = 0.0  # where the tissue surface is now
    platform_error_m: float = 0.0  # the platform's reference minus its lift
    body_m: float = 0.0  # the end-effector body's deflection on the PLA frame (+x)
    body_v: float = 0.0
    body_accel: float = 0.0
    sensor_n: float = 0.0  # what the FT300 flange carries (gravity tared), before its filter

    @property
    def output_angle(self) -> float:
        return self.theta


class Physics:
    """Integrates the end-effector. ``current_ref(state)`` is evaluated every substep."""

    def __init__(self, params: PlantParams, disturbance: Disturbance | None = None) -> None:
        self.p = params
        self.disturbance: Disturbance = disturbance or NoMotion()
        #: an external force on the probe (bench fixtures: a force gauge, a hammer), N
        self.external: Callable[[PlantState], float] | None = None
        n, r = params.gear_ratio, params.pulley_radius_m
        x0 = params.start_position_m
        self._precompute()
        d0 = self.disturbance(0.0)
        self.tissue = Tissue(params)
        #: the tissue platform (None: an ideal position source, ``platform_lead_m`` = 0)
        self.platform = Platform(params, d0) if params.platform_lead_m > 0.0 else None
        # start at rest in static equilibrium: the belt already carries the probe's weight
        self.state = PlantState(theta=x0 * n / r, x=x0, winding_c=params.ambient_c,
                                board_c=params.ambient_c, surface_m=params.surface_m - d0,
                                slip_m=params.gravity_n / self._k1, belt_n=-params.gravity_n,
                                body_m=params.gravity_n / self._kf if self._kf else 0.0)

    def _precompute(self) -> None:
        p = self.p
        n, r = p.gear_ratio, p.pulley_radius_m
        self._k = r / n  # m of belt per rad of motor shaft
        self._tau_c_gear = p.gearbox_coulomb_n * self._k  # motor-side Coulomb torque
        self._b_gear = p.motor_damping_nm_s_per_rad
        self._alpha = 1.0 - math.exp(-p.substep_s / p.current_time_constant_s)
        self._fg = p.gravity_n
        # the belt drive: both spans in parallel (k_b, the paper's figure) until the slack
        # span unloads at twice the tensioner's preload; then one span (k_b / 2) carries
        # it, up to the tooth-jump (slip) force
        self._k1 = p.belt_stiffness_n_per_m
        self._k2 = p.belt_stiffness_n_per_m / 2.0
        # the body (motor, pulley, rails) on the PLA frame below the FT300: 0 = rigid
        self._kf = p.frame_stiffness_n_per_m
        self._cf = 2.0 * p.frame_damping_ratio * math.sqrt(self._kf * p.body_mass_kg)
        self._knee_n = min(2.0 * p.tensioner_preload_n, p.belt_slip_force_n)
        self._knee_m = self._knee_n / self._k1
        self._slip_m = self._knee_m + (p.belt_slip_force_n - self._knee_n) / self._k2
        self._pitch = p.belt_tooth_pitch_m
        # the motor's electromagnetic torque constant: the paper's K_t is a calibrated
        # force per amp at the pulley under load, so it already has the gear's load loss in it
        self._kt_em = p.torque_constant_nm_per_a * (1.0 + p.gear_load_friction)
        self._mu_load = p.gear_load_friction * self._k  # motor-side friction per N of belt
        self._cog = p.cogging_torque_nm
        self._cog_n = p.cogging_periods_per_rev  # per motor-shaft revolution (theta)
        self._rip = p.torque_ripple_fraction
        self._rip_n = p.ripple_periods_per_rev
        h = p.substep_s
        # the fast loop's constants, in its order (run_until): each one computed as the
        # reference substep computes it, so the two agree bit for bit
        self._consts = (
            self._k, self._alpha, self._slip_m, self._knee_m, self._knee_n,
            self._k1, self._k2, p.belt_damping_n_s_per_m, self._kt_em, self._rip, self._rip_n,
            self._b_gear, self._cog, self._cog_n, p.rotor_inertia_kg_m2,
            h / p.rotor_inertia_kg_m2, self._tau_c_gear, self._mu_load,
            p.stiction_ratio - 1.0, p.stribeck_velocity_m_s / self._k, self._fg, p.travel_m,
            p.endstop_stiffness_n_per_m, p.endstop_damping_n_s_per_m, p.rail_viscous_n_s_per_m,
            h / p.probe_mass_kg, p.probe_mass_kg, p.rail_coulomb_n, p.stribeck_velocity_m_s,
            self._kf, self._cf, p.body_mass_kg, p.phase_resistance_ohm, p.ambient_c,
            p.winding_thermal_resistance_k_per_w, p.winding_thermal_capacity_j_per_k,
            p.board_loss_ohm, p.board_thermal_resistance_k_per_w,
            p.board_thermal_capacity_j_per_k, p.surface_m)

    def contact_force(self, x: float, v: float, t: float) -> tuple[float, float]:
        """The tissue's reaction at probe position ``x`` and speed ``v`` now (without
        advancing its relaxation), and where its surface is."""
        surface, sdot = self._surface(t)
        return self.tissue.peek(x - surface, v - sdot), surface

    def _surface(self, t: float) -> tuple[float, float]:
        """Where the tissue surface is and how fast it moves along +x."""
        p = self.p
        plat = self.platform
        if plat is not None:
            return p.surface_m - plat.surface_lift_m, -plat.surface_speed_m_s
        # an ideal source: surface velocity by a small central difference
        h = 1e-4
        sdot = -(self.disturbance(t + h) - self.disturbance(t - h)) / (2 * h)
        return p.surface_m - self.disturbance(t), sdot

    @property
    def belt_stiffness_n_per_m(self) -> float:
        """The belt drive's small-load stiffness (both spans carrying: the paper's k_b)."""
        return self._k1

    def belt_force(self, stretch: float) -> float:
        """The belt drive's spring force at this stretch, below the slip force."""
        if -self._knee_m <= stretch <= self._knee_m:
            return self._k1 * stretch
        return math.copysign(self._knee_n + self._k2 * (abs(stretch) - self._knee_m), stretch)

    def tooth_jump(self, stretch: float) -> float:
        """How far the belt slips (m, signed) at a stretch beyond the slip force: whole teeth
        (``belt_tooth_pitch_m``) until the stretch is back below it; 0 pitch: just enough
        (a perfectly plastic slip that holds the slip force)."""
        over = abs(stretch) - self._slip_m
        pitch = self._pitch
        if pitch <= 0.0:
            return math.copysign(over, stretch)
        return math.copysign(math.ceil(over / pitch) * pitch, stretch)

    def advance(self, duration: float, current_ref: Callable[[PlantState], float]) -> None:
        """Integrate ``duration`` seconds in whole substeps (remainder carried in time)."""
        p = self.p
        h = p.substep_s
        steps = int(duration / h + 1e-9)
        for _ in range(steps):
            self._substep(h, current_ref(self.state))

    def _substep(self, h: float, i_ref: float) -> None:
        p, s = self.p, self.state
        k = self._k
        # current loop
        s.current_a += (i_ref - s.current_a) * self._alpha
        i = s.current_a
        # belt (tensioner knee); beyond the slip force the teeth jump
        stretch = k * s.theta - s.x - s.slip_m
        stretch_rate = k * s.omega - s.v
        if stretch > self._slip_m or stretch < -self._slip_m:
            jump = self.tooth_jump(stretch)
            s.slip_m += jump
            f_spring = self.belt_force(stretch - jump)
        else:
            f_spring = self.belt_force(stretch)
        f_belt = f_spring + p.belt_damping_n_s_per_m * stretch_rate
        # the platform moves the tissue; the tissue answers the probe
        plat = self.platform
        if plat is not None:
            plat.step(h, self.disturbance(s.t), s.contact_n)
            s.platform_error_m = self.disturbance(s.t) - plat.lift_m
        surface, sdot = self._surface(s.t)
        f_contact = self.tissue.step(h, s.x + s.body_m - surface, s.v + s.body_v - sdot)
        s.surface_m = surface
        f_stop = 0.0
        if s.x < 0.0:
            f_stop = -p.endstop_stiffness_n_per_m * s.x - (
                p.endstop_damping_n_s_per_m * min(s.v, 0.0))
        elif s.x > p.travel_m:
            f_stop = -p.endstop_stiffness_n_per_m * (s.x - p.travel_m) - (
                p.endstop_damping_n_s_per_m * max(s.v, 0.0))
        # motor shaft: electromagnetic torque with ripple, cogging, gear friction with load
        th = s.theta
        tau_em = self._kt_em * i
        if self._rip:
            tau_em *= 1.0 + self._rip * math.sin(self._rip_n * th)
        tau = tau_em - k * f_belt - self._b_gear * s.omega
        if self._cog:
            tau -= self._cog * math.sin(self._cog_n * th)
        omega = s.omega + h * tau / p.rotor_inertia_kg_m2
        omega = _friction(omega, s.omega, h / p.rotor_inertia_kg_m2,
                          self._tau_c_gear + self._mu_load * abs(f_spring),
                          p.stiction_ratio, p.stribeck_velocity_m_s / k)
        # probe
        f = f_belt - f_contact + self._fg + f_stop - p.rail_viscous_n_s_per_m * s.v
        if self.external is not None:
            f += self.external(s)
        v_free = s.v + h * (f / p.probe_mass_kg - s.body_accel)  # on the moving body
        v = _friction(v_free, s.v, h / p.probe_mass_kg, p.rail_coulomb_n, p.stiction_ratio,
                      p.stribeck_velocity_m_s)
        s.accel = (v - s.v) / h
        if self._kf:
            # the body carries the reactions of everything that acts on the carriage from it
            # (belt, stops, rail drag and friction); the frame holds it to the flange
            on_carriage = (f_belt + f_stop - p.rail_viscous_n_s_per_m * s.v
                           + p.probe_mass_kg * (v - v_free) / h)
            spring = -self._kf * s.body_m - self._cf * s.body_v
            s.body_accel = (spring - on_carriage) / p.body_mass_kg
            s.body_v += h * s.body_accel
            s.body_m += h * s.body_v
            s.sensor_n = spring + self._fg
        else:
            s.sensor_n = f_contact + p.probe_mass_kg * s.accel
        s.omega, s.v = omega, v
        s.theta += h * omega
        s.x += h * v
        s.contact_n, s.belt_n, s.endstop_n = f_contact, f_belt, f_stop
        # thermal: copper loss 1.5 I^2 R (q-current amplitude), R rising with temperature
        r_w = p.phase_resistance_ohm * (1.0 + 0.00393 * (s.winding_c - 25.0))
        p_w = 1.5 * i * i * r_w
        s.winding_c += h * (p_w - (s.winding_c - p.ambient_c) / p.winding_thermal_resistance_k_per_w
                            ) / p.winding_thermal_capacity_j_per_k
        p_b = i * i * p.board_loss_ohm
        s.board_c += h * (p_b - (s.board_c - p.ambient_c) / p.board_thermal_resistance_k_per_w
                          ) / p.board_thermal_capacity_j_per_k
        s.t += h

    def run_until(self, t_end: float, t_event: float, current_ref: Callable[[PlantState], float],
                  sensor: _FilterSink | None = None, heat_c: float = 0.0,
                  firmware: _Firmware | None = None) -> int:
        """The fast loop: substeps while ``t + h <= t_end`` (to 1e-12 s), stopping early after
        the substep that reaches ``t_event``. Returns how many substeps it took.

        Physically and numerically the same as calling :meth:`_substep` (the reference)
        each substep, then adding ``heat_c`` to the board and feeding ``sensor``'s low-pass
        the flange force: the same operations in the same order, on locals
        (``tests/test_plant_physics.py`` checks it bit for bit). ``current_ref`` sees an
        up-to-date ``t``, ``theta``, ``omega``, ``winding_c``, ``board_c`` and
        ``current_a``; the other fields of the state are written back at the end only.
        ``firmware`` (the emulator whose ``current_ref`` this is) may offer a held current
        (:meth:`~.firmware.FirmwareEmulator.held_current`): then its speed filter runs
        here, and ``current_ref`` is called only once a timeout or the thermal limits
        could matter, exactly when the firmware itself would act on them.
        With an external force (a bench fixture, which reads the whole state) it runs
        the reference substep instead.
        """
        s = self.state
        h = self.p.substep_s
        t = s.t
        limit_t = t_end + 1e-12
        if t + h > limit_t:
            return 0
        if self.external is not None:
            n = 0
            while t + h <= limit_t:
                self._substep(h, current_ref(s))
                s.board_c += heat_c
                if sensor is not None:
                    fl = sensor.filtered_n
                    sensor.filtered_n = s.sensor_n if fl is None else (
                        fl + (s.sensor_n - fl) * sensor.filter_alpha(h))
                t = s.t
                n += 1
                if t >= t_event:
                    break
            return n
        (k, alpha_i, slip_max, knee_m, knee_n, k1, k2, c_belt, kt_em, rip, rip_n,
         b_gear, cog, cog_n, j_rotor, h_over_j, tau_c_gear, mu_load, stiction_m1, vs_motor,
         fg, travel, k_stop, c_stop, c_rail, h_over_m, m_p, rail_c, vs_rail, kf, cf, m_body,
         r_phase, amb, r_w_th, c_w_th, r_loss, r_b_th, c_b_th, surface0) = self._consts
        disturbance = self.disturbance
        # breathing (disturbance.Breathing.__call__, inlined: the same operations)
        breathing = type(disturbance) is Breathing
        if breathing:
            assert isinstance(disturbance, Breathing)
            br_amp, br_w, br_start = (disturbance.amplitude_m, disturbance.angular_rate,
                                      disturbance.start_s)
        # the firmware's current mode (firmware.FirmwareEmulator.current_ref, inlined)
        hold = firmware.held_current() if firmware is not None else None
        if firmware is not None:
            fw_vel, fw_alpha, fw_gear = (firmware.velocity_out, firmware.speed_alpha,
                                         firmware.gear)
            fw_last, fw_timeout = firmware.last_command_t, firmware.timeout_s
        # the tissue (tissue.Tissue.step and .peek, inlined)
        tis = self.tissue
        t_k, t_n, t_b, t_k0b, t_lam, t_g, t_1mg = (tis._k, tis._n, tis._b, tis._k0 / tis._b
                                                   if tis._b > 0.0 else 0.0, tis._lam, tis._g,
                                                   1.0 - tis._g)
        t_decay = tis.decay_for(h)
        relax, fe_prev = tis.relax_n, tis._elastic_prev
        # the platform (platform.Platform.step, inlined)
        plat = self.platform
        if plat is not None:
            (pl_mpr, pl_h_mpr, pl_kp, pl_kd, pl_ki, pl_lim, pl_ke, pl_gear, pl_supply,
             pl_r, pl_stage_n, pl_loss, pl_drag, pl_kt, pl_j, pl_k_mount, pl_c_mount,
             pl_m_stage) = plat.consts(h)
            pl_phi, pl_omega, pl_int, pl_i, pl_ref_prev = (plat.phi, plat.omega, plat.integral,
                                                           plat.current_a, plat._ref_prev)
            pl_sag, pl_sag_rate = plat.sag_m, plat.sag_rate
        # the FT300's low-pass
        if sensor is not None:
            filt = sensor.filtered_n
            f_alpha = sensor.filter_alpha(h)
        exp, sin, copysign = math.exp, math.sin, math.copysign
        theta, omega, x, v, slip = s.theta, s.omega, s.x, s.v, s.slip_m
        i, wc, bc = s.current_a, s.winding_c, s.board_c
        body_m, body_v, body_accel = s.body_m, s.body_v, s.body_accel
        contact = s.contact_n
        plat_err, surface = s.platform_error_m, s.surface_m
        f_belt = s.belt_n
        f_stop = s.endstop_n
        accel = s.accel
        sensor_n = s.sensor_n
        n = 0
        while t + h <= limit_t:
            if hold is not None and not (
                    (fw_timeout and t - fw_last > fw_timeout) or wc > TRIP_C or bc > DERATE_C):
                fw_vel += (omega / fw_gear - fw_vel) * fw_alpha
                i_ref = hold
            else:
                if hold is not None:  # from here on the firmware decides, substep by substep
                    assert firmware is not None
                    firmware.velocity_out = fw_vel
                    hold = None
                s.t, s.theta, s.omega, s.current_a, s.winding_c, s.board_c = (
                    t, theta, omega, i, wc, bc)
                i_ref = current_ref(s)
            # current loop
            i += (i_ref - i) * alpha_i
            # belt (tensioner knee); beyond the slip force the teeth jump
            stretch = k * theta - x - slip
            stretch_rate = k * omega - v
            if stretch > slip_max or stretch < -slip_max:
                jump = self.tooth_jump(stretch)
                slip += jump
                f_spring = self.belt_force(stretch - jump)
            elif -knee_m <= stretch <= knee_m:
                f_spring = k1 * stretch
            else:
                f_spring = copysign(knee_n + k2 * (abs(stretch) - knee_m), stretch)
            f_belt = f_spring + c_belt * stretch_rate
            # the platform moves the tissue; the tissue answers the probe
            if breathing:
                d = 0.0 if t < br_start else br_amp * sin(br_w * (t - br_start))
            else:
                d = disturbance(t)
            if plat is not None:
                ref = d / pl_mpr
                ref_rate = (d - pl_ref_prev) / pl_h_mpr
                pl_ref_prev = d
                err = ref - pl_phi
                pl_int += err * h
                pi = pl_kp * err + pl_kd * (ref_rate - pl_omega) + pl_ki * pl_int
                if pi > pl_lim:
                    pi = pl_lim
                elif pi < -pl_lim:
                    pi = -pl_lim
                if pi * pl_omega > 0.0:
                    headroom = (pl_supply - abs(pl_ke * pl_omega * pl_gear)) / pl_r
                    if headroom < 0.0:
                        headroom = 0.0
                    api = abs(pi)
                    pi = copysign(api if api < headroom else headroom, pi)
                pl_i = pi
                load = (pl_stage_n + contact) * pl_mpr
                pdv = h * (abs(load) * pl_loss + pl_drag) / pl_j
                pw = pl_omega + h * (pl_kt * pi - load) / pl_j
                if pw > pdv:
                    pw -= pdv
                elif pw < -pdv:
                    pw += pdv
                else:
                    pw = 0.0
                pl_omega = pw
                pl_phi += h * pw
                acc = (contact - pl_k_mount * pl_sag - pl_c_mount * pl_sag_rate) / pl_m_stage
                pl_sag_rate += h * acc
                pl_sag += h * pl_sag_rate
                plat_err = d - pl_phi * pl_mpr
                surface = surface0 - (pl_phi * pl_mpr - pl_sag)
                sdot = -(pl_omega * pl_mpr - pl_sag_rate)
            else:
                sdot = -(disturbance(t + 1e-4) - disturbance(t - 1e-4)) / (2 * 1e-4)
                surface = surface0 - d
            depth = x + body_m - surface
            if depth <= 0.0:
                fe = 0.0
            elif t_b > 0.0:
                fe = t_k0b * math.expm1(t_b * depth)
            else:
                fe = float(t_k * depth ** t_n)
            relax = (relax + t_g * (fe - fe_prev)) * t_decay
            fe_prev = fe
            if depth <= 0.0:
                f_contact = 0.0
            else:
                fc = t_1mg * fe + relax + t_lam * fe * (v + body_v - sdot)
                f_contact = fc if fc > 0.0 else 0.0
            if x < 0.0:
                f_stop = -k_stop * x - (c_stop * (v if v < 0.0 else 0.0))
            elif x > travel:
                f_stop = -k_stop * (x - travel) - (c_stop * (v if v > 0.0 else 0.0))
            else:
                f_stop = 0.0
            # motor shaft: electromagnetic torque with ripple, cogging, gear friction with load
            tau_em = kt_em * i
            if rip:
                tau_em *= 1.0 + rip * sin(rip_n * theta)
            tau = tau_em - k * f_belt - b_gear * omega
            if cog:
                tau -= cog * sin(cog_n * theta)
            w_new = omega + h * tau / j_rotor
            speed = omega if omega >= 0.0 else -omega
            fr = (tau_c_gear + mu_load * abs(f_spring)) * (
                1.0 + stiction_m1 * exp(-(speed / vs_motor) ** 2))
            dv = h_over_j * fr
            if w_new > dv:
                w_new -= dv
            elif w_new < -dv:
                w_new += dv
            else:
                w_new = 0.0
            # probe
            rail_drag = c_rail * v
            f = f_belt - f_contact + fg + f_stop - rail_drag
            v_free = v + h * (f / m_p - body_accel)
            speed = v if v >= 0.0 else -v
            dv = h_over_m * (rail_c * (1.0 + stiction_m1 * exp(-(speed / vs_rail) ** 2)))
            if v_free > dv:
                v_new = v_free - dv
            elif v_free < -dv:
                v_new = v_free + dv
            else:
                v_new = 0.0
            accel = (v_new - v) / h
            if kf:
                on_carriage = f_belt + f_stop - rail_drag + m_p * (v_new - v_free) / h
                spring = -kf * body_m - cf * body_v
                body_accel = (spring - on_carriage) / m_body
                body_v += h * body_accel
                body_m += h * body_v
                sensor_n = spring + fg
            else:
                sensor_n = f_contact + m_p * accel
            omega, v = w_new, v_new
            theta += h * w_new
            x += h * v_new
            contact = f_contact
            # thermal: copper loss 1.5 I^2 R (q-current amplitude), R rising with temperature
            r_w = r_phase * (1.0 + 0.00393 * (wc - 25.0))
            wc += h * (1.5 * i * i * r_w - (wc - amb) / r_w_th) / c_w_th
            bc += h * (i * i * r_loss - (bc - amb) / r_b_th) / c_b_th
            bc += heat_c
            t += h
            if sensor is not None:
                filt = sensor_n if filt is None else filt + (sensor_n - filt) * f_alpha
            n += 1
            if t >= t_event:
                break
        if not n:
            return 0
        s.t, s.theta, s.omega, s.current_a, s.winding_c, s.board_c = t, theta, omega, i, wc, bc
        if hold is not None:
            assert firmware is not None
            firmware.velocity_out = fw_vel
        s.x, s.v, s.slip_m = x, v, slip
        s.body_m, s.body_v, s.body_accel = body_m, body_v, body_accel
        s.contact_n, s.belt_n, s.endstop_n = contact, f_belt, f_stop
        s.accel, s.sensor_n, s.surface_m, s.platform_error_m = accel, sensor_n, surface, plat_err
        tis.relax_n, tis._elastic_prev = relax, fe_prev
        if plat is not None:
            plat.phi, plat.omega, plat.integral, plat.current_a = pl_phi, pl_omega, pl_int, pl_i
            plat._ref_prev, plat.sag_m, plat.sag_rate = pl_ref_prev, pl_sag, pl_sag_rate
        if sensor is not None:
            sensor.filtered_n = filt
        return n


def _friction(v_new: float, v_old: float, h_over_m: float, coulomb: float,
              stiction_ratio: float, v_stribeck: float) -> float:
    """Apply Coulomb/Stribeck friction implicitly: an impulse that may bring the body to
    rest but never reverses it. At rest it holds up to the breakaway force."""
    speed = abs(v_old)
    f = coulomb * (1.0 + (stiction_ratio - 1.0) * math.exp(-(speed / v_stribeck) ** 2))
    dv = h_over_m * f
    if v_new > dv:
        return v_new - dv
    if v_new < -dv:
        return v_new + dv
    return 0.0


class _Firmware(Protocol):
    """What the fast loop needs of the firmware emulator (``firmware.FirmwareEmulator``)."""

    velocity_out: float
    last_command_t: float
    speed_alpha: float
    timeout_s: float
    gear: float

    def held_current(self) -> float | None: ...


class _FilterSink(Protocol):
    """What the fast loop feeds: the FT300 model's internal low-pass (``Ft300Model``)."""

    filtered_n: float | None

    def filter_alpha(self, h: float) -> float: ...
