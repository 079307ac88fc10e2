"""Fault hooks: what the plant can be told to do wrong, for the safety tests.

Each hook is plain data the plant reads every step; set them from tests at any time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


@dataclass(slots=True)
class FaultHooks:
    drop_rx_fraction: float = 0.0  # commands the firmware never sees
    drop_tx_fraction: float = 0.0  # replies that never reach the bus
    reply_delay_s: float = 0.0  # extra delay on every reply
    silent: bool = False  # the motor answers nothing (and still obeys? see silent_obeys)
    silent_obeys: bool = True  # silent but still executing commands (a dead transceiver TX)
    error_code: int = 0  # forced error code in every status (the firmware then cuts current)
    encoder_offset_rad: float = 0.0  # added to reported position while set
    encoder_glitch_frames: int = 0  # this many next status frames carry a wild position
    encoder_glitch_rad: float = 3.0
    ft_dropout: bool = False  # the force sensor sends nothing
    ft_spike_n: float = 0.0  # added to the next ``ft_spike_samples`` samples
    ft_spike_samples: int = 0
    ft_nan_samples: int = 0  # this many next samples are NaN
    freeze_status: bool = False  # status frames repeat the last values exactly
    ft_gain: float = 1.0  # the sensor's gain (0: a dead sensor that streams zeros)
    board_heat_c_per_s: float = 0.0  # extra heating of the driver board (a blocked fan)
    status_temperature_c: float = math.nan  # a lying status: this temperature (NaN: the true)
    status_current_a: float = math.nan  # a lying status: this current (NaN: the true)
    status_velocity_rad_s: float = math.nan  # a lying status: this speed (NaN: the true)
    no_command_timeout: bool = False  # the motor's own command timeout never acts (set off)

    def clear(self) -> None:
        """Back to a healthy plant."""
        defaults = FaultHooks()
        for f in fields(self):
            setattr(self, f.name, getattr(defaults, f.name))
