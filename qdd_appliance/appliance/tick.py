"""One control tick, a pipeline over one frozen record: sense -> estimate -> assess ->
decide -> limit -> send -> observe. A mixin of :class:`~.core.Appliance` (the loop in
core.py runs it, and sends and observes): the attributes below are the appliance's.

1. drain the operator's commands (commands.py);
2. sense: the newest motor status (an implausible encoder jump is dropped), FT300
   samples; estimate: the estimator, which runs one period behind, takes them and
   projects its state to now. Both become the tick's
   :class:`~..safety.record.TickRecord` (:attr:`record`);
3. assess: the interlocks read the record and return an
   :class:`~..safety.record.Assessment`; a trip latches FAULT (and always wins);
4. decide: the state decides the current (motion.py for the approach and the release,
   the force controller in contact); limit: the derating interlocks bound it with the
   assessment's limits;
5. after the command is on the bus: the filter's covariance and deferred FT300
   samples, and the sensorless twin's half step.
"""

from __future__ import annotations

import math
from collections import deque
from time import perf_counter

from ..control.dither import Dither
from ..errors import BusError
from ..estimation.kalman import Estimate
from ..estimation.twin import SensorlessTwin
from ..hardware.estop import EstopInput
from ..hardware.forcesample import ForceSample
from ..safety.faults import Fault, Limit, Trip
from ..safety.record import Assessment, TickRecord
from ..safety.states import ENERGISED, State
from .commands import OperatorCommands
from .ktwatch import KtWatch
from .records import ForceSource

FORCE_RATE_TAU_S = 0.005  # low-pass on the estimated force's rate of change
TRACK_TICKS = 64  # the probe's recent places, to find where it was at an FT300 sample
_new = tuple.__new__


class Tick(OperatorCommands):
    estop_input: EstopInput | None
    force_source: ForceSource
    marks: list[float]
    _arm_refused: str
    _auto_arm_until: float
    _dither: Dither
    _fade_from_a: float | None
    _fault_from_a: float
    _force_prev: float
    _ft_new: list[ForceSample]
    _kt_scale: float
    kt_watch: KtWatch | None
    _force_rate: float
    _ft_ref: tuple[float, float]
    _last_two_ft: list[float]
    _link_handled: bool
    _drops_seen: int
    link_drops: int
    _max_a: float
    _new_status: bool
    _peak_a: float
    _r: float
    _sent: list[float]
    _shadow_every: int
    _shadow_force: float
    _track: deque[tuple[float, float]]
    _twin_in: tuple[float, bool, bool, float, float] | None
    record: TickRecord | None

    def _sense(self, now: float, dt: float) -> Estimate:
        try:
            status = self.motor.poll()
        except BusError:
            status = None
            self.interlocks.bus_result(False)
        ks = self._kt_scale  # model amps per motor amp: 1 unless derating (ktwatch.py)
        self.estimator.advance(self._sent[1] * ks, dt)  # the filter runs one period behind
        self._new_status = status is not None
        fresh_encoder = False
        if status is not None:
            x = status.position_rad * self._r
            if self.interlocks.encoder_plausible(x):
                self._x, self._v = x, status.velocity_rad_s * self._r
                self.estimator.update_encoder(self._x, self._v, dt)
                fresh_encoder = True
        samples = self._ft_new = self.force_source.poll()
        # the twin steps after the command (_after_send), on what this tick read
        self._twin_in = (dt, fresh_encoder, bool(samples), self._sent[1] * ks,
                         self._sent[0] * ks)
        for s in samples:
            self.estimator.update_force(s.force_n, s.t_measured)
            if math.isfinite(s.force_n):
                self._last_ft_time = now
                self._last_two_ft = [self._last_two_ft[1], s.force_n]
                # the stopping bound starts from the smaller of the last two samples (one
                # noisy sample alone must not trip), at the place of the newer one
                self._ft_ref = (min(self._last_two_ft), self._position_at(s.t_measured))
        est = self.estimator.estimate(self._sent[0] * ks, dt)
        self._track.append((now, est.position_m))
        f = est.force_n
        if math.isfinite(self._force_prev) and math.isfinite(f):
            a = dt / (FORCE_RATE_TAU_S + dt)
            self._force_rate += a * ((f - self._force_prev) / dt - self._force_rate)
        self._force_prev = f
        return est

    def _record(self, now: float, est: Estimate) -> TickRecord:
        """The tick's record of what it sensed and estimated (built once, from a plain
        tuple: half the cost of the named tuple's own constructor)."""
        motor, last_two = self.motor, self._last_two_ft
        ft_ref = self._ft_ref
        return _new(TickRecord, (
            now, self.machine.state, motor.last_status, motor.status_age(),
            self._new_status, motor.status_surplus(), est, self.estimator.healthy(),
            self._force_rate, min(last_two), last_two[1], now - self._last_ft_time,
            ft_ref[0], ft_ref[1], self._shadow_force,
            self._sent[1],  # in force when the status was measured
            self._v, self.estimator.progress_speed(), self.setpoint_n, self._missed))

    def _position_at(self, t: float) -> float:
        """The probe's estimated place at time ``t`` (from the last TRACK_TICKS ticks; the
        oldest known if ``t`` is older: the bound only gets more careful)."""
        x = self._track[-1][1] if self._track else self._x
        for ti, xi in reversed(self._track):
            x = xi
            if ti <= t:
                break
        return x

    def _after_send(self) -> None:
        """After the command is on the bus, what the next ticks need but this one does not
        wait for: the filter's covariance and deferred FT300 samples (ForceEstimator.finish)
        and the sensorless twin's half step."""
        sent = self._sent  # [now, a tick ago]: the next reading's interval, the projection's
        self.estimator.finish(sent[1], sent[0])
        if self._shadow is not None and self._twin_in is not None:
            if self.kt_watch is not None:
                # the motor's own amps (the twin's are scaled): the check fits the motor
                self._check_kt(self.kt_watch, self._twin_in[3] / self._kt_scale)
            self._step_shadow(self._shadow, *self._twin_in)
            self._twin_in = None

    def _check_kt(self, watch: KtWatch, i_interval: float) -> None:
        """The force-per-amp check (ktwatch.py): the current and speed the encoder
        reading described; in the first ``window_s`` of a contact, this tick's FT300 samples
        fitted and the bands judged."""
        now = self.estimator.t
        check, m = watch.check, self.machine
        fitting = m.state is State.IN_CONTACT and now - m.since < check.params.window_s
        if not (fitting or m.state is State.ARMED):
            return  # the ring is only read in the window: filled from the approach on
        check.see(now, i_interval, self.estimator.motor_speed_m_s)
        if not fitting:
            return
        for s in self._ft_new:
            rejected = check.rejected
            if not check.update(s.force_n, s.t_measured):
                continue
            if check.rejected != rejected:  # a non-finite or diverging fit: dropped
                self.machine.note(now, "force-per-amp fit diverged: restarted from the "
                                  "model", float(check.rejected))
            note, trip = watch.judge(now)
            if trip is not None and not self.machine.faults & trip.fault:
                self._trip(trip, now)
            elif note is not None:
                self.machine.note(now, note, check.ratio)
            self._kt_scale = watch.scale

    def _step_shadow(self, shadow: SensorlessTwin, dt: float, fresh_encoder: bool,
                     busy: bool, i_interval: float, i_now: float) -> None:
        """The sensorless twin (estimation/twin.py), decimated: it only has to notice a
        lying FT300 within tens of ms, so it steps at SHADOW_RATE_HZ with the mean
        current of the interval (every 4th tick caught the dead FT300 of the fault
        matrix after 132 ms instead of 88), its prediction on one tick and its
        correction on the next; a tick that fuses an FT300 sample (``busy``) does neither,
        so the costliest ticks do not add the twin's half to the filter's update.
        ``i_interval`` is the current in force over the interval the encoder reading
        describes, ``i_now`` the one in force since."""
        self._shadow_q += i_interval * dt
        self._shadow_t += dt
        self._shadow_n += 1
        if busy:
            return
        if shadow.pending:  # the second half of the step the last tick began
            self._shadow_force = shadow.correct(dt)
            return
        if self._shadow_n < self._shadow_every or not fresh_encoder:
            return
        span = self._shadow_t
        shadow.predict(self._shadow_q / span, span, self._x, self._v, i_now)
        self._shadow_q = self._shadow_t = 0.0
        self._shadow_n = 0

    def tick(self, now: float, dt: float) -> float:
        """One control period up to its command; returns the current to command. Marks the
        end of the estimator, interlock and controller sections in :attr:`marks`."""
        marks = self.marks
        self._drain(now)
        es = self.estop_input
        if es is not None and es.pressed:  # before anything is decided: this tick is zero
            self._hardware_stop(now)
        est = self._sense(now, dt)
        rec = self._record(now, est)
        self.record = rec
        self.estimate = est
        marks[1] = perf_counter()
        m = self.machine
        m.context(est.force_n, est.position_m * 1000.0)
        verdict = self.interlocks.assess(rec)
        trip = verdict.trip
        if trip is not None and not m.faults & trip.fault:  # each cause latches once
            self._trip(trip, now)
        self._watch_link(now)
        if now <= self._auto_arm_until and m.state is State.STANDBY:
            self._auto_arm(now)
        marks[2] = perf_counter()
        amps = self._command(now, dt, rec, verdict)
        marks[3] = perf_counter()
        return amps

    def _command(self, now: float, dt: float, rec: TickRecord, limits: Assessment) -> float:
        """What the state decides, within the derating interlocks' ``limits``."""
        m = self.machine
        self.interlocks.active_limit = Limit.NONE  # until limit_current says otherwise
        amps = self._decide(now, dt, rec.estimate)
        if not math.isfinite(amps):
            self._trip(Trip(Fault.SOFTWARE, f"controller returned {amps!r}"), now)
            amps = 0.0
        if m.state not in ENERGISED:
            return 0.0  # FAULT, STANDBY, BOOT: never energised
        if m.pending is not None or self._fade_from_a is not None:
            return amps  # a ramp down from what was last sent: already within the limits
        if m.state is State.IN_CONTACT and self._dither.active:
            amps += self._dither.at(now)  # before the limits: they bound the sum
        amps = self.interlocks.limit_current(amps, limits, rec, max_a=self._max_a,
                                             peak_a=self._peak_a)
        # derating (ktwatch.py): a stronger motor than believed gets less current for the
        # same believed force; the scale is at least 1, so this only ever lowers it
        return amps / self._kt_scale

    def _auto_arm(self, now: float) -> None:
        refusal = self._arm_refusal()
        if refusal is None:
            self._auto_arm_until = -math.inf
            self._arm(now, "auto-armed")
        elif refusal != self._arm_refused:
            self._arm_refused = refusal
            self.machine.note(now, f"auto-arm waiting: {refusal}")

    def _hardware_stop(self, now: float) -> None:
        if not self.machine.faults & Fault.ESTOP:  # latched once; reset while pressed: no
            self._trip(Trip(Fault.ESTOP, "hardware emergency stop pressed (or its line "
                            "broken)"), now)

    def _trip(self, trip: Trip, now: float) -> None:
        self._fault_from_a = self._sent[0]
        self.machine.trip(trip, now)
        self._controlling = False

    def _watch_link(self, now: float) -> None:
        drops = self.link_drops  # a loss seen even if the link was back before this tick
        if self.link_ok and drops == self._drops_seen:
            if self._link_handled:  # (flag arithmetic is slow: only when it changes)
                self._link_handled = False
                self.interlocks.warnings &= ~Fault.LINK_LOSS
            return
        if not self.machine.energised:
            self._drops_seen = drops  # nothing to release
            return
        if self._link_handled and drops == self._drops_seen:
            return
        self._drops_seen = drops
        self._link_handled = True
        self.interlocks.warnings |= Fault.LINK_LOSS
        policy = self.cfg.safety.link_loss_policy
        if policy != "hold" and self.machine.state is not State.RELEASING:
            self.machine.begin_release(now, f"operator link lost: {policy}",
                                       retract=policy == "retract")
            self._release_from_n = self._release_start()

    def _decide(self, now: float, dt: float, est: Estimate) -> float:
        m = self.machine
        state = m.state
        if m.pending is not None:  # a release-policy trip: ramp down, then FAULT
            frac = 1.0 - (now - m.since) / max(self.cfg.safety.fault_ramp_s, 1e-9)
            if frac <= 0.0:
                m.latch_pending(now)
                return 0.0
            return self._fault_from_a * frac
        if self._fade_from_a is not None and state is State.RELEASING:
            frac = 1.0 - (now - m.since) / max(self.cfg.safety.stop_fade_s, 1e-9)
            return self._fade_from_a * max(0.0, frac)
        if state is State.ARMED:
            return self._approach(now, dt, est)
        if state is State.IN_CONTACT:
            if self.force_profile is not None:
                self._profile_setpoint(now, est)
            return self.controller.step(self.setpoint_n, est, dt)
        if self.force_profile is not None and state is not State.STANDBY:
            self.force_profile = None  # a release or a trip ends it
        if state is State.RELEASING:
            return self._release(now, dt, est)
        return 0.0


__all__ = ["FORCE_RATE_TAU_S", "TRACK_TICKS", "Tick"]
