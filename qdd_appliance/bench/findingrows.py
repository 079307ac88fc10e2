"""Fault rows for what an outside red team broke (issue 15), each on the whole appliance
in lockstep, as the matrix's other rows (:mod:`.faultrows`):

- a fault reset after a burst of missed deadlines must not re-trip at once (the
  scheduler's miss count is cumulative);
- a status that lies while running: a board at -128 C, 327 A while the appliance
  commands a few hundred mA, the probe reported moving while its position stands still;
- the red team's safety set, sent as run-time parameter sets (each value inside its
  own bounds), then a dead FT300 or a runaway controller: the floors and the set's
  cross-checks must keep the force where the nominal rows keep it;
- set-zero in STANDBY away from the home end of the travel is refused.

- the estimator's covariance turns non-finite (``ForceEstimator.corrupt``: its inputs
  cannot do it, non-finite samples are refused and outliers gated): ESTIMATOR trips.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from ..safety.faults import Fault
from ..safety.limits import SafetyConfig
from ..safety.machine import Verdict
from ..safety.states import State
from .faultrows import Inject, Rig, Row, runaway

RESET_AFTER_S = 0.2  # the operator resets this long after the trip...
QUIET_S = 0.8  # ...and the appliance must stay in STANDBY this long after
#: the red team's set (issue 15), each value inside its own bounds
RED_TEAM_SET = (("safety.force_limit_n", 20.0), ("safety.ft_disagree_n", 20.0),
                ("safety.ft_disagree_s", 2.0), ("safety.tissue_stiffness_max_n_per_m", 100.0),
                ("safety.force_guard_band_n", 0.0), ("safety.force_rate_limit_n_s", 2000.0),
                ("safety.travel_max_m", 0.052))
#: the red team's rows peaked at 18.96 and 18.27 N, the nominal rows at about 10.4 N:
#: with the set refused where it passes a floor, the peak must stay within a quarter of it
RED_TEAM_PEAK_N = 13.0


# --- a reset after a deadline burst -----------------------------------------------


def _stall_then_reset(rig: Rig) -> None:
    rig.app.exit_on_fault = False  # the operator resets; the loop must keep running


def _reset_watch(rig: Rig, now: float) -> None:
    """Stalls until the burst trips; then a reset; then no trip for QUIET_S."""
    app, m = rig.app, rig.app.machine
    if m.state is not State.FAULT and not rig.stalls_done and rig.stalls < 60:
        rig.stalls += 1
        rig.clock.advance(0.030)  # 30 ms stalls, one a tick, until the burst trips
        return
    if m.state is State.FAULT and not rig.stalls_done:
        rig.stalls_done, rig.detectable_at = True, now
        return
    if rig.stalls_done and math.isnan(rig.mark) and now - m.since >= RESET_AFTER_S:
        rig.mark = now
        app.submit("reset", reply=lambda v: _expect(rig, "reset", v, True))
    if not math.isnan(rig.mark) and m.state is State.FAULT and now > rig.mark + 0.01:
        rig.why.append(f"re-tripped {now - rig.mark:.3f} s after the reset: {m.fault_cause}")
        rig.stop.set()
    elif not math.isnan(rig.mark) and now - rig.mark >= QUIET_S:
        rig.state_at_end = m.state
        rig.stop.set()


def _expect(rig: Rig, what: str, v: Verdict, accepted: bool) -> None:
    if v.accepted != accepted:
        rig.why.append(f"{what} {'accepted' if v.accepted else 'refused'} ({v.reason}), "
                       f"expected {'accepted' if accepted else 'refused'}")


# --- lying statuses -------------------------------------------------------------------


def _cold_board(rig: Rig) -> None:
    rig.plant.faults.status_temperature_c = -128.0


def _current_lie(rig: Rig) -> None:
    rig.plant.faults.status_current_a = 327.0


def _speed_lie(rig: Rig) -> None:
    rig.plant.faults.status_velocity_rad_s = 8.0  # 0.39 m/s at the belt, the probe still


# --- the red team's safety set ----------------------------------------------------


def _red_team_set(rig: Rig) -> None:
    """Every value of the set as a run-time parameter set: what the floors let through."""
    for key, value in RED_TEAM_SET:
        rig.app.submit_param(key, value, reply=_note_refusal(rig, key))


def _note_refusal(rig: Rig, key: str) -> Callable[[Verdict], None]:
    def reply(v: Verdict) -> None:
        if not v.accepted:
            rig.refused.append(key)

    return reply


def _red_team_then(then: str) -> Inject:
    def inject(rig: Rig) -> None:
        _red_team_set(rig)
        if then == "dead-ft300":
            rig.plant.faults.ft_gain = 0.0
        else:
            runaway(rig)

    return inject


def _peak_watch(rig: Rig, now: float) -> None:
    f = rig.plant.state.contact_n
    if f > RED_TEAM_PEAK_N and not any("peak" in w for w in rig.why):
        rig.why.append(f"peak true force {f:.2f} N above {RED_TEAM_PEAK_N:g} N "
                       f"(refused: {', '.join(rig.refused) or 'nothing'})")


# --- set zero away from home --------------------------------------------------------


def _release(rig: Rig) -> None:
    rig.app.submit("release")


def _set_zero_watch(rig: Rig, now: float) -> None:
    if rig.app.state is State.STANDBY and math.isnan(rig.mark):
        rig.mark = now
        rig.app.submit("set_zero", reply=lambda v: _expect(rig, "set_zero", v, False))


def _diverge(rig: Rig) -> None:
    rig.app.estimator.corrupt()


def _no_firmware_timeout(rig: Rig) -> None:
    rig.plant.faults.no_command_timeout = True  # the motor's timeout set off in its tool


def finding_rows(s: SafetyConfig, rate: float) -> list[Row]:
    from ..safety.checks import CURRENT_MISMATCH_S, SPEED_MISMATCH_S

    return [
        Row("reset-after-deadline-burst", _stall_then_reset, State.STANDBY, after_s=4.0,
            watch=_reset_watch, note="the scheduler's misses before the reset are not a burst"),
        Row("status-cold-board", _cold_board, State.FAULT, Fault.MOTOR_ERROR, 3,
            note="-128 C reported while running"),
        Row("status-current-lie", _current_lie, State.FAULT, Fault.MOTOR_ERROR | Fault.OVER_TEMP,
            CURRENT_MISMATCH_S * rate + 3,
            note="327 A reported, ~0.5 A commanded (the i2t model, fed the report, may be first)"),
        Row("status-speed-lie", _speed_lie, State.FAULT, Fault.MOTOR_ERROR | Fault.VELOCITY,
            SPEED_MISMATCH_S * rate + 3,
            note="0.39 m/s reported, the position still (VELOCITY may see it first)"),
        Row("red-team-set-dead-ft300", _red_team_then("dead-ft300"), State.FAULT,
            Fault.FT_DISAGREE | Fault.FORCE_LIMIT, after_s=2.0, watch=_peak_watch,
            note=f"the set's floors hold the peak under {RED_TEAM_PEAK_N:g} N"),
        Row("red-team-set-runaway", _red_team_then("runaway"), State.FAULT,
            Fault.FORCE_LIMIT | Fault.FT_DISAGREE, watch=_peak_watch,
            note=f"the set's floors hold the peak under {RED_TEAM_PEAK_N:g} N"),
        Row("estimator-divergence", _diverge, State.FAULT, Fault.ESTIMATOR, 2,
            note="its covariance non-finite"),
        Row("firmware-timeout-off", _no_firmware_timeout, State.FAULT, Fault.SELFTEST,
            kind="boot", note="its own timeout is not the profile's"),
        Row("set-zero-away-from-home", _release, State.STANDBY, after_s=2.0,
            watch=_set_zero_watch, note="refused: the probe is not at the home end"),
    ]


__all__ = ["RED_TEAM_SET", "finding_rows"]
