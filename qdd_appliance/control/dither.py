"""Current dither for sensorless force estimation.

Without the FT300, the contact force is read from the motor's force balance:
current, less damping, inertia and friction. While the gearbox slides, its
friction has a known sign and a known level (identified by the friction sweep of
``qdd plant characterize``). While it sticks, static friction can take any value
in a band of about +/-3.5 N at the probe, and the estimate is blind. Under
breathing, a probe that follows the surface stops twice per cycle. Without
dither it sticks 20-30 % of the time, and the sensorless loop's error is 2.5 N.

A sinusoidal current added to the controller's output keeps the rotor sliding
back and forth, so friction is never static. At 100 Hz (eight times the 13 Hz
probe-on-belt mode, ten samples per period at 1 kHz) the belt filters the
rotor's +/-0.1 mm motion. The probe, and the patient, see a ripple of about
0.2 N. The costs are a hum, about 0.8 W more copper loss at 3 A, and gearbox
wear. That is why only the sensorless mode dithers: with the FT300 the friction
is measured, and a 100 Hz ripple would alias into its 100 Hz samples.

Time is passed in; the dither is a pure function of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Samples per dither period the loop must at least give (rate_hz / frequency_hz).
MIN_SAMPLES_PER_PERIOD = 4.0


@dataclass(frozen=True, slots=True)
class Dither:
    amplitude_a: float = 0.0
    frequency_hz: float = 100.0

    @property
    def active(self) -> bool:
        return self.amplitude_a > 0.0

    def at(self, t: float) -> float:
        """The dither current at time ``t`` (s); zero when not active."""
        return self.amplitude_a * math.sin(2.0 * math.pi * self.frequency_hz * t)
