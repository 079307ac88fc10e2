"""What ``qdd monitor`` shows of each appliance: the latest values, from decoded messages.

Pure code: :class:`DeviceView` folds :class:`~qdd_appliance.link.station.monitor.Received`
messages into the latest state, force, setpoint, position, temperature, faults
and last event of one device, and renders them as a line or as JSON.
HEARTBEAT gives the state (``custom_mode``), MAV_STATE and the armed flag;
QDD_PROBE_STATE the values; on a high-latency link QDD_HIGH_LATENCY stands in
for both (centinewtons and micrometres are converted); QDD_EVENT and
STATUSTEXT on the events key are the last event; QDD_CENTRING_REQUEST the travel
centring's open request (its seq, distance and urgency; one with urgency 0 clears it).

The age of each figure (:meth:`DeviceView.ages`: the state, the values, the last
event) is the time since it was received plus the estimated one-way link delay
(:attr:`Received.delay_s`, half the round trip of the monitor's event-log query; 0
until one was made, which ``delay_known`` says), so on a 30 s link a value shown is
known to be at least 30 s old. The line shows the values' age once it passes
``STALE_S``, with a prediction of the present (:mod:`.predict`: the setpoint held in
contact, the breathing fitted to the positions), marked "predicted now"; ``as_json``
carries it under ``predicted``, apart from the measured figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..dialect import qdd as mav2
from ..profilewire import NO_SEGMENT
from ..texts import TextJoiner, text_of
from .monitor import Received
from .predict import Prediction, Predictor

_CN_INVALID = -32768
_UM_INVALID = 65535
_DEGC_INVALID = -128


def state_name(state: int | None) -> str:
    if state is None:
        return "?"
    entry = mav2.enums["QDD_STATE"].get(state)
    return f"state {state}" if entry is None else entry.name.removeprefix("QDD_STATE_")


def fault_names(flags: int) -> list[str]:
    """The QDD_FAULT_FLAGS set in ``flags``, without the prefix (unknown bits by value)."""
    names = []
    for bit in range(32):
        if flags & (1 << bit):
            entry = mav2.enums["QDD_FAULT_FLAGS"].get(1 << bit)
            names.append(str(1 << bit) if entry is None
                         else entry.name.removeprefix("QDD_FAULT_"))
    return names


def _fmt(value: float, spec: str) -> str:
    return "    -" if math.isnan(value) else format(value, spec)


ENERGISED_STATES = (2, 3, 4)  # QDD_STATE: ARMED, IN_CONTACT, RELEASING
STALE_S = 2.0  # the line shows the values' age beyond this


@dataclass
class DeviceView:
    """The latest of one device; feed it with :meth:`update`."""

    device: str
    state: int | None = None
    mav_state: int | None = None
    armed: bool | None = None
    setpoint_n: float = math.nan
    force_n: float = math.nan
    force_ft_n: float = math.nan
    position_mm: float = math.nan
    temperature_c: float = math.nan
    current_a: float = math.nan
    loop_rate_hz: float = math.nan
    fault_flags: int = 0
    #: the force profile playing (QDD_PROBE_STATE.profile_*): id, segment, time into it
    profile: tuple[int, int, float] | None = None
    #: the travel centring's open request (QDD_CENTRING_REQUEST): seq, distance (m),
    #: urgency; None when none is open (urgency 0 cleared it)
    centring: tuple[int, float, int] | None = None
    last_event: str = ""
    last_event_seq: int = 0
    heartbeats: int = 0
    samples: int = 0  # QDD_PROBE_STATE or QDD_HIGH_LATENCY
    last_seen: float = math.nan
    counts: dict[str, int] = field(default_factory=dict)
    #: when each figure was true, on the monitor's clock: "state", "values", "event"
    known_at: dict[str, float] = field(default_factory=dict)
    delay_known: bool = False
    predictor: Predictor = field(default_factory=Predictor, repr=False, compare=False)
    _texts: TextJoiner = field(default_factory=TextJoiner, repr=False, compare=False)

    @property
    def complete(self) -> bool:
        """A heartbeat and a probe state (or a high-latency summary) have been seen."""
        return self.heartbeats > 0 and self.samples > 0

    def update(self, r: Received) -> None:
        msg = r.msg
        self.last_seen = r.t
        self.counts[r.name] = self.counts.get(r.name, 0) + 1
        if _GROUPS.get(r.name) is not None and not r.recovered and not (
                isinstance(msg, mav2.MAVLink_heartbeat_message)
                and msg.type == mav2.MAV_TYPE_GCS):  # an operator's beat says nothing here
            self.delay_known = self.delay_known or not math.isnan(r.delay_s)
            self.known_at[_GROUPS[r.name]] = r.t - (0.0 if math.isnan(r.delay_s)
                                                    else r.delay_s)
        if isinstance(msg, mav2.MAVLink_heartbeat_message) and msg.type != mav2.MAV_TYPE_GCS:
            self.heartbeats += 1
            self.state = int(msg.custom_mode)
            self.mav_state = int(msg.system_status)
            self.armed = bool(msg.base_mode & mav2.MAV_MODE_FLAG_SAFETY_ARMED)
            if self.state != mav2.QDD_STATE_IN_CONTACT:
                self.centring = None  # the appliance ends it with contact: an urgency 0
                #                       lost on the way must not leave it on screen
        elif isinstance(msg, mav2.MAVLink_qdd_probe_state_message):
            self._probe(msg)
            self._predict_from(r)
        elif isinstance(msg, mav2.MAVLink_qdd_high_latency_message):
            self._high_latency(msg)
            self._predict_from(r)
        elif isinstance(msg, mav2.MAVLink_qdd_centring_request_message):
            self.centring = None if msg.urgency == 0 else (
                int(msg.seq), float(msg.distance), int(msg.urgency))
        elif isinstance(msg, mav2.MAVLink_qdd_event_message):
            self.last_event_seq = int(msg.seq)
            self.last_event = f"#{msg.seq} {text_of(msg)}"
        elif isinstance(msg, mav2.MAVLink_statustext_message) and r.kind == "events":
            whole = self._texts.add(msg)  # a long one comes in chunks
            if whole is not None:
                self.last_event = whole

    def _predict_from(self, r: Received) -> None:
        if not r.recovered and self.state is not None:
            known = r.t - (0.0 if math.isnan(r.delay_s) else r.delay_s)
            self.predictor.add(known, self.state, self.setpoint_n, self.position_mm)

    def _probe(self, msg: mav2.MAVLink_qdd_probe_state_message) -> None:
        self.samples += 1
        self.state = int(msg.state)
        # energised exactly in ARMED, IN_CONTACT and RELEASING: newer than the last beat
        self.armed = self.state in ENERGISED_STATES
        self.setpoint_n, self.force_n = float(msg.force_setpoint), float(msg.force)
        self.force_ft_n, self.position_mm = float(msg.force_ft), float(msg.position)
        self.temperature_c, self.current_a = float(msg.temperature), float(msg.current)
        self.loop_rate_hz, self.fault_flags = float(msg.loop_rate), int(msg.fault_flags)
        seg = int(msg.profile_segment)  # id 0 from an appliance without the extension
        self.profile = None if seg == NO_SEGMENT or not msg.profile_id else (
            int(msg.profile_id), seg, float(msg.profile_time))

    def _high_latency(self, msg: mav2.MAVLink_qdd_high_latency_message) -> None:
        self.samples += 1
        self.state, self.fault_flags = int(msg.state), int(msg.fault_flags)

        def cn(v: int) -> float:
            return math.nan if v == _CN_INVALID else v / 100.0

        self.setpoint_n, self.force_n = cn(msg.force_setpoint), cn(msg.force_mean)
        self.position_mm = math.nan if msg.position == _UM_INVALID else msg.position / 1000.0
        self.temperature_c = math.nan if msg.temperature == _DEGC_INVALID \
            else float(msg.temperature)

    def ages(self, now: float) -> dict[str, float]:
        """Seconds since each figure was true (``now`` on the monitor's clock)."""
        return {k: round(max(0.0, now - t), 3) for k, t in sorted(self.known_at.items())}

    def line(self, now: float | None = None) -> str:
        armed = "armed" if self.armed else "safe " if self.armed is not None else "?    "
        faults = ",".join(fault_names(self.fault_flags)) or "-"
        event = f"  last: {self.last_event}" if self.last_event else ""
        age = None if now is None else self.ages(now).get("values")
        if now is not None and age is not None and age > STALE_S:
            event = f"  ({age:.0f} s old){_predicted(self.predictor.predict(now))}" + event
        return (f"{self.device:<12} {state_name(self.state):<10} {armed} "
                f"F={_fmt(self.force_n, '6.2f')} N (set {_fmt(self.setpoint_n, '5.2f')})  "
                f"x={_fmt(self.position_mm, '6.2f')} mm  T={_fmt(self.temperature_c, '5.1f')} C"
                f"  faults={faults}{_profile(self.profile)}{_centring(self.centring)}{event}")

    def as_json(self, now: float | None = None) -> dict[str, object]:
        def num(v: float) -> float | None:
            return None if math.isnan(v) else round(v, 4)

        ages: dict[str, object] = {} if now is None else {
            "age_s": self.ages(now), "age_includes_link_delay": self.delay_known,
            "predicted": _predicted_json(self.predictor.predict(now))}
        return ages | {
            "device": self.device, "state": state_name(self.state), "state_value": self.state,
            "mav_state": self.mav_state, "armed": self.armed,
            "force_n": num(self.force_n), "force_ft_n": num(self.force_ft_n),
            "setpoint_n": num(self.setpoint_n), "position_mm": num(self.position_mm),
            "temperature_c": num(self.temperature_c), "current_a": num(self.current_a),
            "loop_rate_hz": num(self.loop_rate_hz), "fault_flags": self.fault_flags,
            "faults": fault_names(self.fault_flags), "last_event": self.last_event,
            "profile": None if self.profile is None else {
                "id": self.profile[0], "segment": self.profile[1],
                "segment_t_s": num(self.profile[2])},
            "centring": None if self.centring is None else {
                "seq": self.centring[0], "distance_m": num(self.centring[1]),
                "urgency": self.centring[2]},
            "last_event_seq": self.last_event_seq, "messages": dict(sorted(self.counts.items())),
        }


def _profile(p: tuple[int, int, float] | None) -> str:
    if p is None:
        return ""
    into = "waiting for contact" if math.isnan(p[2]) else f"+{p[2]:.2f} s"
    return f"  profile {p[0]} segment {p[1]} {into}"


def _centring(c: tuple[int, float, int] | None) -> str:
    if c is None:
        return ""
    how = "urgent" if c[2] >= 2 else "advisory"
    return f"  centring {_fmt(c[1] * 1000.0, '+.1f')} mm {how} #{c[0]}"


def _predicted(p: Prediction | None) -> str:
    if p is None or (math.isnan(p.force_n) and math.isnan(p.position_mm)):
        return ""
    return (f" predicted now: F={_fmt(p.force_n, '5.2f')} N "
            f"x={_fmt(p.position_mm, '6.2f')} mm")


def _predicted_json(p: Prediction | None) -> dict[str, object] | None:
    if p is None:
        return None
    return {"horizon_s": round(p.horizon_s, 3),
            **{k: None if math.isnan(v) else round(v, 4) for k, v in (
                ("force_n", p.force_n), ("position_mm", p.position_mm),
                ("breathing_period_s", p.period_s))}}


_GROUPS = {"HEARTBEAT": "state", "QDD_PROBE_STATE": "values", "QDD_HIGH_LATENCY": "values",
           "QDD_EVENT": "event"}


class Views:
    """One :class:`DeviceView` per device seen."""

    def __init__(self) -> None:
        self.devices: dict[str, DeviceView] = {}

    def update(self, r: Received) -> DeviceView:
        view = self.devices.get(r.device)
        if view is None:
            view = self.devices[r.device] = DeviceView(r.device)
        view.update(r)
        return view


__all__ = ["DeviceView", "Views", "fault_names", "state_name"]
