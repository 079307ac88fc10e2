"""The arm that honours the appliance's travel centring requests (control/centring.py).

The end-effector's base hangs on a position-controlled arm; along the probe axis the arm
can move it by ``offset_m`` (+ toward the tissue). Physically the tissue surface relative
to the base then comes closer by the offset, which is how the plant applies it
(:attr:`.physics.Physics.base_offset_m`: added to the probe tip's place and speed where
the tissue is met; the end stops are on the base and do not move with it).

A request reaches the arm's controller after ``delay_s`` (the link and the arm's servo
interface); it acts once per ``seq`` (the appliance repeats a correction under its seq
for a lossy link). Its distance is taken from where the arm is then: the target becomes the
arm's place plus the distance (urgency 0, a cleared request: hold where it is); the
arm's reference moves toward the target at no more than ``max_speed_m_s``, and the base
follows the reference through a critically damped second-order lag of ``bandwidth_hz``
(as :class:`.arm.ArmParams`). ``max_offset_m`` bounds the arm's reach either way. It is
stepped at ``step_s`` up to the plant's time (:meth:`advance`), no link imported: the
rig hands it the requests (app/rig.py)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class CentringArmParams:
    delay_s: float = 0.100  # request to motion: the link plus the arm's servo interface
    bandwidth_hz: float = 1.0  # the arm's Cartesian position bandwidth (critically damped)
    max_speed_m_s: float = 0.005  # a careful re-centring speed beside a patient
    max_offset_m: float = 0.040  # the arm's reach along the probe axis, either way
    step_s: float = 1e-3


class CentringArm:
    """The arm's offset of the end-effector's base along the probe axis (m, + toward
    the tissue) and its speed, from the requests it was handed."""

    def __init__(self, params: CentringArmParams | None = None) -> None:
        self.p = params or CentringArmParams()
        self.offset_m = 0.0
        self.speed_m_s = 0.0
        self.target_m = 0.0
        self.reference_m = 0.0
        self.t = 0.0
        self.requests = 0  # corrections taken (one per seq)
        self._queue: deque[tuple[float, float, int]] = deque()  # (due, distance, urgency)
        self._seq = -1

    def request(self, t: float, seq: int, distance_m: float, urgency: int) -> None:
        """A centring request sent at ``t`` (the appliance's time, the plant's in lockstep);
        a repeat of the last seq is not acted on again."""
        if seq != self._seq and math.isfinite(distance_m):
            self._seq = seq
            self._queue.append((t + self.p.delay_s, distance_m, urgency))

    def advance(self, t: float) -> None:
        """Step the arm up to ``t`` (whole steps of ``step_s``)."""
        p = self.p
        h = p.step_s
        wn = 2.0 * math.pi * p.bandwidth_hz
        dmax = p.max_speed_m_s * h
        while self.t + h <= t + 1e-12:
            queue = self._queue
            while queue and queue[0][0] <= self.t:
                _, distance, urgency = queue.popleft()
                self.requests += 1
                goal = self.offset_m + distance if urgency > 0 else self.offset_m
                self.target_m = max(-p.max_offset_m, min(p.max_offset_m, goal))
                if urgency == 0:
                    self.reference_m = self.target_m
            step = self.target_m - self.reference_m
            self.reference_m += max(-dmax, min(dmax, step))
            acc = wn * wn * (self.reference_m - self.offset_m) - 2.0 * wn * self.speed_m_s
            self.speed_m_s += h * acc
            self.offset_m += h * self.speed_m_s
            self.t += h


__all__ = ["CentringArm", "CentringArmParams"]
