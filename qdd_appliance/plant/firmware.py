"""Emulation of the AK motor's firmware: command decoding, its inner loops, its replies.

It decodes frames exactly as :mod:`qdd_appliance.protocol` says the motor does for
its profile, runs the mode the last valid command selected (current, duty, brake,
speed, position, position-velocity, MIT impedance), enforces the command timeout,
current limit and thermal protection, and builds status frames with the
quantisation the frame imposes. It knows nothing of buses or threads.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from .. import protocol
from ..errors import ProtocolError
from ..protocol import CanFrame, MitCommand, MitSpecial, MotorStatus, ServoCommand, ServoPacket
from ..protocol.firmwarecodec import FirmwareCodec
from ..protocol.profiles import FirmwareProfile
from . import physics
from .faults import FaultHooks
from .params import PlantParams
from .physics import PlantState

#: Inner-loop gains of the emulated firmware (not published: plausible values, see docs).
SPEED_KP_A_PER_RAD_S = 0.05  # motor side
SPEED_KI_A_PER_RAD = 2.0
POS_KP_A_PER_RAD = 20.0  # output side
POS_KD_A_PER_RAD_S = 0.36
POS_KI_A_PER_RAD_S = 20.0
BRAKE_GAIN_A_PER_RAD_S = 0.5
BUS_VOLTAGE_V = 24.0
SET_ZERO_SILENCE_S = 1.0
DERATE_START_C = physics.DERATE_C
TRIP_C = physics.TRIP_C


@dataclass(slots=True)
class FirmwareCounters:
    rx_valid: int = 0
    rx_invalid: int = 0
    rx_dropped: int = 0
    tx: int = 0
    tx_dropped: int = 0
    timeouts: int = 0


_SERVO_MODES = {
    ServoPacket.DUTY: "duty", ServoPacket.CURRENT: "current",
    ServoPacket.CURRENT_BRAKE: "brake", ServoPacket.RPM: "rpm",
    ServoPacket.POSITION: "position", ServoPacket.POSITION_VELOCITY: "pv",
}


class FirmwareEmulator:
    def __init__(self, profile: FirmwareProfile, motor_id: int, params: PlantParams,
                 faults: FaultHooks, rng: random.Random) -> None:
        self.profile = profile
        self.motor_id = motor_id
        self._codec = FirmwareCodec(profile, motor_id)  # the two calls of every tick, bound
        self.p = params
        self.faults = faults
        self.rng = rng
        self.counters = FirmwareCounters()
        self.mode = "idle"
        self.value = 0.0  # setpoint of the active mode
        self.mit: MitCommand | None = None
        self.motor_mode = profile.family != "mit-v1"  # V1 waits for ENTER
        self.last_command_t = -math.inf
        self.unresponsive_until = -math.inf
        self.origin_rad = 0.0  # output-shaft angle that reads as zero
        self.velocity_out = 0.0  # the firmware's filtered output speed (rad/s)
        self.integral = 0.0
        self.pv_target = 0.0
        self.pv_pos = 0.0
        self.pv_vel = 0.0
        self.pv_vmax = 0.0
        self.pv_amax = 0.0
        self.fault_code = 0  # latched firmware fault (thermal); cleared by a cool-down
        self._last_status: MotorStatus | None = None
        self._codes = {name: code for code, name in profile.error_codes.items()}
        self._now = 0.0
        self._n = params.gear_ratio
        # constants of the per-substep path (current_ref)
        self._h = params.substep_s
        self.speed_alpha = self._h / (profile.status.speed_filter_tau_s + self._h)
        self.timeout_s = (profile.command_timeout_ms / 1000.0 if profile.command_timeout_ms
                           else 0.0)
        self._peak_a = profile.motor.peak_current_a
        self.gear = params.gear_ratio

    # --- commands -------------------------------------------------------------------

    def accepts(self, frame: CanFrame) -> bool:
        """Is this frame addressed to this motor at all (before decoding)?"""
        ids = self.profile.ids
        if frame.is_extended != ids.extended or frame.arbitration_id & 0xFF != self.motor_id:
            return False
        if self.profile.family == "servo":
            return frame.arbitration_id & ~0xFFFF == ids.command_base & ~0xFFFF
        return frame.arbitration_id & ~0xFF == ids.command_base

    def on_frame(self, frame: CanFrame, t: float, state: PlantState) -> bool:
        """Apply one frame at time ``t``. True if the firmware should reply to it."""
        self._now = t
        if not self.accepts(frame):
            return False
        if self.faults.silent and not self.faults.silent_obeys:
            return False  # silent and not obeying: the command never reaches the firmware
        if self.faults.drop_rx_fraction and self.rng.random() < self.faults.drop_rx_fraction:
            self.counters.rx_dropped += 1
            return False
        if t < self.unresponsive_until:
            return False
        try:
            cmd = self._codec.command(frame)
        except ProtocolError:
            self.counters.rx_invalid += 1
            return False  # the firmware ignores what it cannot decode
        self.counters.rx_valid += 1
        self.last_command_t = t
        if isinstance(cmd, ServoCommand):
            self._servo(cmd, state)
        elif isinstance(cmd, MitSpecial):
            return self._special(cmd, t, state)
        else:
            self.mode, self.mit = "mit", cmd
        return True

    def _servo(self, cmd: ServoCommand, state: PlantState) -> None:
        pk = cmd.packet
        if pk is ServoPacket.SET_ORIGIN:
            self.origin_rad = state.theta / self._n
            self.mode, self.value = "idle", 0.0
            return
        new_mode = _SERVO_MODES[pk]
        if new_mode != self.mode:
            self.integral = 0.0
        if new_mode == "pv":
            target = math.radians(cmd.value)
            if self.mode != "pv" or target != self.pv_target:
                self.pv_pos, self.pv_vel = self._position(state), self.velocity_out
            self.pv_target = target
            self.pv_vmax = abs(self.profile.motor.erpm_to_output_rad_s(cmd.speed_erpm))
            self.pv_amax = abs(self.profile.motor.erpm_to_output_rad_s(cmd.accel_erpm_s2))
        self.mode = new_mode
        self.value = math.radians(cmd.value) if new_mode == "position" else cmd.value

    def _special(self, cmd: MitSpecial, t: float, state: PlantState) -> bool:
        if cmd is MitSpecial.ENTER:
            self.motor_mode = True
        elif cmd is MitSpecial.EXIT:
            self.motor_mode, self.mode, self.mit = False, "idle", None
        else:
            self.origin_rad = state.theta / self._n
            self.unresponsive_until = t + SET_ZERO_SILENCE_S
            return False
        return True

    # --- the firmware's control interrupt -------------------------------------------

    def _position(self, state: PlantState) -> float:
        return state.theta / self._n - self.origin_rad

    def current_ref(self, state: PlantState) -> float:
        """Called every plant substep: the q-current the firmware asks its FOC loop for."""
        self.velocity_out += (state.omega / self._n - self.velocity_out) * self.speed_alpha
        # the thermal protection (_thermal), its common case first: both cool, no fault
        if self.fault_code or state.winding_c > TRIP_C or state.board_c > TRIP_C:
            self._thermal(state)
        timeout = self.timeout_s
        if (timeout and state.t - self.last_command_t > timeout and self.mode != "idle"
                and not self.faults.no_command_timeout):
            self.mode, self.mit = "idle", None
            self.counters.timeouts += 1
        if self.fault_code or self.faults.error_code or not self.motor_mode:
            return 0.0
        m = self.mode
        if m == "current":
            i = self.value
        elif m == "idle":
            i = 0.0
        else:
            i = self._mode_current(state, self._h)
        limit = self._peak_a if state.board_c <= DERATE_START_C else (
            self._peak_a * self._derate(state))
        return limit if i > limit else -limit if i < -limit else i

    def held_current(self) -> float | None:
        """The current :meth:`current_ref` returns on every substep while nothing changes
        (no frame, no timeout, temperatures below the derating), if the mode holds one
        (current, idle, off, faulted by a hook); None if it must run each substep. The
        plant's fast loop (physics.run_until) then runs the speed filter itself and calls
        :meth:`current_ref` again once a timeout or the temperatures could matter."""
        if self.fault_code:
            return None  # the thermal fault clears itself as it cools: checked each substep
        if self.faults.error_code or not self.motor_mode:
            return 0.0
        m = self.mode
        if m == "current":
            i, limit = self.value, self._peak_a
            return limit if i > limit else -limit if i < -limit else i
        return 0.0 if m == "idle" else None

    def _mode_current(self, state: PlantState, h: float) -> float:
        m = self.mode
        if m == "current":
            return self.value
        if m == "idle":
            return 0.0
        kt = self.profile.motor.torque_constant_nm_per_a
        if m == "duty":
            ke = kt / 1.5
            return (self.value * BUS_VOLTAGE_V - ke * state.omega) / self.p.phase_resistance_ohm
        if m == "brake":
            i = -BRAKE_GAIN_A_PER_RAD_S * state.omega
            return max(-self.value, min(self.value, i))
        if m == "rpm":
            w_ref = self.value * 2 * math.pi / 60.0 / self.profile.motor.pole_pairs
            err = w_ref - state.omega
            self.integral += err * h
            return SPEED_KP_A_PER_RAD_S * err + SPEED_KI_A_PER_RAD * self.integral
        if m == "mit" and self.mit is not None:
            c = self.mit
            tau = c.kp * (c.position_rad - self._position(state)) + c.kd * (
                c.velocity_rad_s - self.velocity_out) + c.torque_nm
            return tau / (kt * self._n)
        target, v_ff = self.value, 0.0
        if m == "pv":
            target, v_ff = self._profile_step(h)
        err = target - self._position(state)
        self.integral += err * h
        return (POS_KP_A_PER_RAD * err + POS_KD_A_PER_RAD_S * (v_ff - self.velocity_out)
                + POS_KI_A_PER_RAD_S * self.integral)

    def _profile_step(self, h: float) -> tuple[float, float]:
        """Trapezoidal position-velocity profile toward ``pv_target``."""
        dist = self.pv_target - self.pv_pos
        vmax, amax = self.pv_vmax, max(self.pv_amax, 1e-6)
        stop = self.pv_vel * self.pv_vel / (2 * amax)
        direction = 1.0 if dist > 0 else -1.0
        want = 0.0 if abs(dist) <= stop + abs(self.pv_vel) * h else direction * vmax
        dv = max(-amax * h, min(amax * h, want - self.pv_vel))
        self.pv_vel += dv
        self.pv_pos += self.pv_vel * h
        if abs(self.pv_target - self.pv_pos) < 1e-5 and abs(self.pv_vel) < amax * h:
            self.pv_pos, self.pv_vel = self.pv_target, 0.0
        return self.pv_pos, self.pv_vel

    def _derate(self, state: PlantState) -> float:
        t = state.board_c
        if t <= DERATE_START_C:
            return 1.0
        return max(0.0, (TRIP_C - t) / (TRIP_C - DERATE_START_C))

    def _thermal(self, state: PlantState) -> None:
        if state.winding_c > TRIP_C:
            self.fault_code = self._codes.get("over-temperature", 1)
        elif state.board_c > TRIP_C:
            self.fault_code = self._codes.get("MOSFET over-temperature",
                                              self._codes.get("over-temperature", 1))
        elif self.fault_code and max(state.winding_c, state.board_c) < TRIP_C - 10.0:
            self.fault_code = 0  # cooled down: the firmware clears its thermal fault

    # --- replies --------------------------------------------------------------------

    def status(self, state: PlantState) -> MotorStatus:
        f = self.faults
        if f.freeze_status and self._last_status is not None:
            return self._last_status
        pos = self._position(state) + f.encoder_offset_rad
        if f.encoder_glitch_frames > 0:
            f.encoder_glitch_frames -= 1
            pos += f.encoder_glitch_rad * (1 if self.rng.random() < 0.5 else -1)
        st = MotorStatus(
            motor_id=self.motor_id,
            position_rad=pos,
            velocity_rad_s=self.velocity_out,
            current_a=state.current_a + self.rng.gauss(0.0, self.p.current_noise_a),
            temperature_c=state.board_c,
            error_code=f.error_code or self.fault_code,
        )
        if f.status_temperature_c == f.status_temperature_c:  # not NaN: a lie
            st = st._replace(temperature_c=f.status_temperature_c)
        if f.status_current_a == f.status_current_a:
            st = st._replace(current_a=f.status_current_a)
        if f.status_velocity_rad_s == f.status_velocity_rad_s:
            st = st._replace(velocity_rad_s=f.status_velocity_rad_s)
        self._last_status = st
        return st

    def reply_frame(self, state: PlantState) -> CanFrame:
        return self._codec.reply(self.status(state))


def quantised(profile: FirmwareProfile, status: MotorStatus) -> MotorStatus:
    """What a host decodes from ``status`` after the frame's quantisation."""
    return protocol.decode_reply(profile, protocol.encode_reply(profile, status))
