"""One force reading along the probe axis, as a force source delivers it (the FT300 on
its serial port, or the plant's model of it): the device's type, which the plant uses."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ForceSample:
    t_measured: float  # when the sensor sampled (plant time)
    t_available: float  # when the host can have it
    force_n: float  # along the probe axis, pushing into tissue positive


__all__ = ["ForceSample"]
