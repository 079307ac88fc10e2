"""A Robotiq FT 300-like force sensor on the probe axis: 100 Hz, filtered, noisy,
quantised, late.

It measures the contact force plus the probe carriage's inertial reaction (the
sensor sits between arm and end-effector), after a gravity tare. The sensor's
internal low-pass (first order, ``ft_filter_hz``) runs on every plant substep
(:meth:`Ft300Model.observe`); each 100 Hz sample reads the filter, adds the
datasheet-level noise and the N/100 quantum, and is delivered ``ft_latency_s`` later.
"""

from __future__ import annotations

import math
import random
from collections import deque

from ..hardware.forcesample import ForceSample
from .faults import FaultHooks
from .params import PlantParams


class Ft300Model:
    def __init__(self, params: PlantParams, faults: FaultHooks, rng: random.Random) -> None:
        self._p = params
        self._faults = faults
        self._rng = rng
        self._period = 1.0 / params.ft_rate_hz
        # the sensor runs on its own clock, and the USB adapter's timer on another: neither
        # is locked to the plant's (or the host's) time, so each run starts at its own
        # phase of both (a draw per plant, deterministic for a seed)
        self._next = self._period * (1.0 - rng.random())
        timer = params.ft_usb_latency_timer_s
        self._usb_phase = timer * rng.random() if timer > 0.0 else 0.0
        self._pending: deque[ForceSample] = deque()
        self.delivered: deque[ForceSample] = deque(maxlen=4096)
        #: added to the timestamps the host sees: plant time -> the host's clock
        #: (set by the real-time runner; 0 in lockstep, where they are the same clock)
        self.time_offset = 0.0
        self._fc = params.ft_filter_hz
        self._h = 0.0
        self._alpha = 1.0
        self.filtered_n: float | None = None  # the internal filter's state (None: unused)

    def observe(self, h: float, force_n: float) -> None:
        """Feed the internal low-pass one substep of the force across the sensor."""
        if self.filtered_n is None:
            self.filtered_n = force_n
            return
        self.filtered_n += (force_n - self.filtered_n) * self.filter_alpha(h)

    def filter_alpha(self, h: float) -> float:
        """The internal low-pass's gain per step of ``h`` seconds."""
        if h != self._h:
            self._h = h
            self._alpha = 1.0 - math.exp(-2.0 * math.pi * self._fc * h) if self._fc > 0 else 1.0
        return self._alpha

    @property
    def next_sample_t(self) -> float:
        """When the next sample is due (plant time)."""
        return self._next

    def sample_due(self, t: float) -> bool:
        return t >= self._next

    def take(self, t: float, contact_n: float, inertial_n: float) -> None:
        """Take one sample at plant time ``t``: the internal filter's output if it has been
        fed (:meth:`observe`), else ``contact_n + inertial_n`` as it is now."""
        self._next += self._period
        if self._next <= t:  # fell behind (large step): resynchronise
            self._next = t + self._period
        f = self._faults
        if f.ft_dropout:
            return
        seen = contact_n + inertial_n if self.filtered_n is None else self.filtered_n
        value = f.ft_gain * seen + self._rng.gauss(0.0, self._p.ft_noise_n)
        q = self._p.ft_quantum_n
        value = round(value / q) * q
        if f.ft_spike_samples > 0:
            f.ft_spike_samples -= 1
            value += f.ft_spike_n
        if f.ft_nan_samples > 0:
            f.ft_nan_samples -= 1
            value = math.nan
        self._pending.append(ForceSample(t, self.available_at(t), value))

    def available_at(self, t_measured: float) -> float:
        """When the host has a sample taken at ``t_measured``: the frame's transmission
        (``ft_latency_s``), then the USB-serial adapter's latency timer
        (``ft_usb_latency_timer_s``): the adapter holds what it received until its timer
        next expires (a short stream never fills its packet), so samples arrive late by
        up to one timer period, and at times two in one packet."""
        t = t_measured + self._p.ft_latency_s
        timer = self._p.ft_usb_latency_timer_s
        if timer > 0.0:
            ph = self._usb_phase
            t = math.ceil((t - ph) / timer - 1e-9) * timer + ph
        return t

    def release(self, t: float) -> None:
        """Move samples whose latency has passed to the host-visible queue."""
        while self._pending and self._pending[0].t_available <= t:
            self.delivered.append(self._pending.popleft())

    def poll(self) -> list[ForceSample]:
        """All samples delivered since the last poll, stamped on the host's clock
        (thread-safe with one producer)."""
        out: list[ForceSample] = []
        off = self.time_offset
        while True:
            try:
                s = self.delivered.popleft()
            except IndexError:
                return out
            out.append(s if off == 0.0 else ForceSample(s.t_measured + off,
                                                        s.t_available + off, s.force_n))
