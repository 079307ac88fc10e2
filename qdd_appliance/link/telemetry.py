"""Telemetry messages from the appliance's plain values: pure builders, time passed in.

- :class:`Sample`: what the control loop hands over at the probe-state rate (four
  references: the tick's snapshot, the estimate, the motor's last status, the force
  profile playing);
- :func:`profile_progress`: the profile playing as QDD_PROBE_STATE's ``profile_*``;
- :func:`probe_state` (QDD_PROBE_STATE), :func:`loop_stats` (QDD_LOOP_STATS),
  :func:`sys_status` (SYS_STATUS); :func:`centring_request` (QDD_CENTRING_REQUEST) and
  :func:`centring_json` (the arm's JSON key);
- :func:`event_cause`, :func:`event_message` and :func:`event_severity`: a state
  machine :class:`~..safety.states.Event` as QDD_EVENT and its STATUSTEXT;
- :class:`Interval`: the running summary QDD_HIGH_LATENCY and HIGH_LATENCY2 report.

``t_s`` arguments are seconds since the appliance started (``time_boot_*`` fields).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..control.centring import CentringRequest
from ..control.forceprofile import ForceProfile
from ..estimation.kalman import Estimate
from ..protocol.status import MotorStatus
from ..safety.states import Event, State
from .attached import LoopStatsView, PlayerView, SnapshotView
from .builders import event, high_latency
from .dialect import qdd as mav2
from .frames import boot_ms, boot_us
from .highlatency2 import high_latency2
from .profilewire import LOCAL_PROFILE_ID, NO_SEGMENT

_SENSORS = mav2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS


@dataclass(frozen=True, slots=True)
class Sample:
    """One probe-state sample, as the loop hands it over (no copying, no packing)."""

    snapshot: SnapshotView
    estimate: Estimate | None
    status: MotorStatus | None
    player: PlayerView | None = None


def _local(profile: ForceProfile) -> int:
    return LOCAL_PROFILE_ID


def profile_progress(player: PlayerView | None, t: float,
                     profile_id: Callable[[ForceProfile], int] = _local
                     ) -> tuple[int, int, float]:
    """(profile id, segment, time into it) of the profile ``player`` plays at loop time
    ``t``: (0, NO_SEGMENT, NaN) when none plays; the time is NaN while it waits for
    contact; the segment is the segment count once past the end."""
    if player is None:
        return 0, NO_SEGMENT, math.nan
    pid, t0 = profile_id(player.profile), player.t0
    if math.isnan(t0):
        return pid, 0, math.nan
    segment, into = player.profile.position(t - t0)
    return pid, min(segment, NO_SEGMENT - 1), into


def state_of(phase: str) -> int:
    """The QDD_STATE of a snapshot's ``phase`` (a State name)."""
    try:
        return int(State[phase])
    except KeyError:
        return int(State.FAULT)


def _std(var: float) -> float:
    return math.sqrt(var) if math.isfinite(var) and var >= 0.0 else math.nan


def probe_state(t_s: float, s: Sample,
                profile_id: Callable[[ForceProfile], int] = _local
                ) -> mav2.MAVLink_qdd_probe_state_message:
    """QDD_PROBE_STATE; ``profile_id`` names the profile playing (the id it was uploaded
    with, see :class:`~.profileupload.PlayedIds`)."""
    snap, est = s.snapshot, s.estimate
    pid, segment, into = profile_progress(s.player, snap.t, profile_id)
    return mav2.MAVLink_qdd_probe_state_message(
        time_boot_us=boot_us(t_s), force_setpoint=snap.setpoint_n, force=snap.force_n,
        force_std=_std(est.force_var) if est else math.nan,
        force_ft=snap.measured_force_n, position=snap.position_mm,
        velocity=est.velocity_m_s * 1000.0 if est else math.nan,
        position_std=_std(est.position_var) * 1000.0 if est else math.nan,
        current_cmd=snap.current_a,
        current=s.status.current_a if s.status is not None else math.nan,
        temperature=snap.temperature_c, state=state_of(snap.phase),
        fault_flags=snap.faults & 0xFFFFFFFF, loop_rate=snap.rate_hz,
        missed_deadlines=min(max(snap.missed, 0), 0xFFFFFFFF),
        active_limit=snap.active_limit & 0xFF, profile_id=pid, profile_segment=segment,
        profile_time=into)


def loop_stats(t_s: float, stats: LoopStatsView | None, *, telemetry_drops: int,
               compute_s: Sequence[float] = ()) -> mav2.MAVLink_qdd_loop_stats_message:
    """QDD_LOOP_STATS; the compute median and p99 of the recent ticks' ``compute_s``
    (the appliance's ring, read on this thread, never the loop's); what the loop does
    not measure (jitter percentiles, CAN load) is NaN."""
    nan = math.nan
    rate = stats.rate_hz if stats else nan
    missed = stats.missed if stats else 0
    late_us = stats.max_late_s * 1e6 if stats else nan
    done = sorted(c for c in compute_s if math.isfinite(c))
    median_us = done[len(done) // 2] * 1e6 if done else nan
    p99_us = done[max(0, math.ceil(0.99 * len(done)) - 1)] * 1e6 if done else nan
    return mav2.MAVLink_qdd_loop_stats_message(
        boot_ms(t_s), rate, min(missed, 0xFFFFFFFF), nan, nan, late_us, median_us, p99_us,
        nan, nan, min(telemetry_drops, 0xFFFFFFFF))


def sys_status(*, healthy: bool, drop_rate: float, errors_comm: int, refused: int,
               telemetry_drops: int) -> mav2.MAVLink_sys_status_message:
    """SYS_STATUS: the motor outputs as the one sensor (healthy unless in FAULT),
    ``drop_rate`` (0..1) of telemetry, frames refused by the codec, commands refused."""
    def u16(n: int) -> int:
        return min(max(n, 0), 0xFFFF)
    return mav2.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, _SENSORS if healthy else 0, 0, 0xFFFF, -1, -1,
        u16(round(drop_rate * 10000)), u16(errors_comm), u16(refused), u16(telemetry_drops),
        0, 0)


def centring_request(t_s: float, r: CentringRequest
                     ) -> mav2.MAVLink_qdd_centring_request_message:
    """QDD_CENTRING_REQUEST for a travel centring request (control/centring.py)."""
    return mav2.MAVLink_qdd_centring_request_message(
        time_boot_ms=boot_ms(t_s), seq=r.seq & 0xFFFFFFFF, distance=r.distance_m,
        urgency=min(max(r.urgency, 0), 0xFF), position=r.position_m, travel=r.travel_m)


def centring_json(t_s: float, r: CentringRequest) -> bytes:
    """The same request as the JSON of ``qdd/D/arm/centring`` (non-finite: null)."""
    def num(v: float) -> float | None:
        return v if math.isfinite(v) else None
    return json.dumps({"time_boot_ms": boot_ms(t_s), "seq": r.seq,
                       "distance_m": num(r.distance_m), "urgency": r.urgency,
                       "position_m": num(r.position_m), "travel_m": num(r.travel_m)},
                      allow_nan=False).encode()


# -- events -----------------------------------------------------------------------------

def event_cause(ev: Event) -> int:
    """The QDD_EVENT_CAUSE of a state machine event."""
    cause, a, b = ev.cause, ev.from_state, ev.to_state
    if a is State.BOOT:
        return mav2.QDD_EVENT_CAUSE_SELFTEST
    if b is State.FAULT or "then FAULT" in cause or "link lost" in cause:
        return mav2.QDD_EVENT_CAUSE_FAULT
    if a is State.FAULT and b is State.STANDBY:
        return mav2.QDD_EVENT_CAUSE_RESET
    if a is State.ARMED and b is State.IN_CONTACT:
        return mav2.QDD_EVENT_CAUSE_CONTACT
    if "fade-out" in cause or "stopped" in cause or "duration reached" in cause:
        return mav2.QDD_EVENT_CAUSE_SHUTDOWN
    if a is State.RELEASING and b is State.STANDBY:
        return mav2.QDD_EVENT_CAUSE_RELEASED
    if "operator" in cause or "armed" in cause:
        return mav2.QDD_EVENT_CAUSE_COMMAND
    return mav2.QDD_EVENT_CAUSE_UNKNOWN


def event_text(ev: Event) -> str:
    if ev.from_state is ev.to_state:
        return f"{ev.to_state.name}: {ev.cause}"
    return f"{ev.from_state.name}->{ev.to_state.name}: {ev.cause}"


def event_severity(ev: Event) -> int:
    """MAV_SEVERITY of the event's STATUSTEXT."""
    if ev.to_state is State.FAULT and ev.from_state is not State.FAULT:
        return mav2.MAV_SEVERITY_CRITICAL
    if event_cause(ev) == mav2.QDD_EVENT_CAUSE_FAULT:
        return mav2.MAV_SEVERITY_ERROR
    if ev.from_state is ev.to_state:
        return mav2.MAV_SEVERITY_NOTICE
    return mav2.MAV_SEVERITY_INFO


def event_message(t_s: float, ev: Event) -> mav2.MAVLink_qdd_event_message:
    """QDD_EVENT for ``ev``; its ``seq`` counts from 1 (the machine's from 0)."""
    return event(t_s, (ev.seq + 1) & 0xFFFFFFFF, from_state=int(ev.from_state),
                 to_state=int(ev.to_state), fault_flags=ev.faults & 0xFFFFFFFF,
                 cause=event_cause(ev), text=event_text(ev), value=ev.value,
                 force=ev.force_n, position=ev.position_mm)


# -- the high-latency summary -------------------------------------------------------------

@dataclass(slots=True)
class Interval:
    """Force mean and maximum and the events since the last QDD_HIGH_LATENCY."""

    force_sum: float = 0.0
    force_n: int = 0
    force_max: float = math.nan
    events: int = 0
    last_event_seq: int = 0

    def add_sample(self, force_n: float) -> None:
        if math.isfinite(force_n):
            self.force_sum += force_n
            self.force_n += 1
            self.force_max = force_n if math.isnan(self.force_max) else max(self.force_max,
                                                                             force_n)

    def add_event(self, ev: Event) -> None:
        self.events += 1
        self.last_event_seq = (ev.seq + 1) & 0xFFFFFFFF

    def messages(self, t_s: float, last: Sample | None, *,
                 last_command: tuple[int, int, int]
                 ) -> tuple[mav2.MAVLink_qdd_high_latency_message,
                            mav2.MAVLink_high_latency2_message]:
        """QDD_HIGH_LATENCY and HIGH_LATENCY2 of the interval, then a fresh interval
        (``last_event_seq`` is kept)."""
        snap = last.snapshot if last is not None else None
        cmd, rid, result = last_command
        state = state_of(snap.phase) if snap else int(State.BOOT)
        faults = (snap.faults & 0xFFFFFFFF) if snap else 0
        setpoint = snap.setpoint_n if snap else math.nan
        mean = self.force_sum / self.force_n if self.force_n else math.nan
        temperature = snap.temperature_c if snap else math.nan
        msg = high_latency(
            t_s, state=state, fault_flags=faults, force_setpoint=setpoint, force_mean=mean,
            force_max=self.force_max, position_mm=snap.position_mm if snap else math.nan,
            temperature_c=temperature, events=self.events,
            last_event_seq=self.last_event_seq, last_command=cmd, last_command_id=rid,
            last_command_result=result)
        hl2 = high_latency2(t_s, state=state, faults=faults, force_setpoint=setpoint,
                            force_mean=mean, force_max=self.force_max,
                            temperature_c=temperature)
        self.force_sum, self.force_n, self.force_max, self.events = 0.0, 0, math.nan, 0
        return msg, hl2


__all__ = ["Interval", "Sample", "centring_json", "centring_request", "event_cause",
           "event_message", "event_severity", "event_text", "loop_stats", "probe_state",
           "profile_progress", "state_of", "sys_status"]
