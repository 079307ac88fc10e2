"""The device's force source: the FT300 on its serial port, or none (sensorless).

On the device (``sim.enabled = false``) the appliance reads the Robotiq FT 300
when ``[ft300] enabled = true`` and runs sensorless otherwise: no FT300 is never a
reason to refuse. :func:`device_force_source` returns the source and the config
the appliance must run with (``control.feedback = "sensorless"`` without a sensor).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import replace

from ..appliance.records import ForceSource, NoForceSensor
from ..config.app import AppConfig
from ..hardware.ft300 import Ft300, Ft300Error, open_ft300

SENSORLESS_KT_WARNING = (
    "warning: sensorless with the firmware profile's K_t ([model] torque_constant_nm_per_a "
    "= 0): the force is only as right as K_t, and a motor 10 % stronger presses 20 % "
    "harder than the estimate says (docs/benchmarks.md). Measure it once with an FT300: "
    "qdd calibrate force-per-amp --probe-blocked")

#: How long to wait at start for the first good FT300 frame (it streams at 100 Hz).
FIRST_FRAME_TIMEOUT_S = 1.0


def device_force_source(stack: ExitStack, cfg: AppConfig, clock: Callable[[], float], *,
                        say: Callable[[str], None] = lambda _: None
                        ) -> tuple[ForceSource, AppConfig]:
    """Open the force source ``cfg`` names; its shutdown goes on ``stack``."""
    ft = cfg.ft300
    if not ft.enabled:
        if cfg.control.feedback != "sensorless":
            say("no FT300 ([ft300] enabled = false): running with sensorless force feedback")
            cfg = replace(cfg, control=replace(cfg.control, feedback="sensorless"))
        if not cfg.model.torque_constant_nm_per_a:
            say(SENSORLESS_KT_WARNING)
        return NoForceSensor(), cfg
    sensor = open_ft300(ft.port, clock, axis_sign=ft.axis_sign, stall_after_s=ft.stall_after_s,
                        invalid_after_s=ft.invalid_after_s)
    stack.callback(_shutdown, sensor)
    start_ft300(sensor, tare=ft.tare_on_start)
    say(f"{sensor.name}: streaming" + (", tared" if ft.tare_on_start else ""))
    return sensor, cfg


def start_ft300(sensor: Ft300, *, tare: bool, timeout_s: float = FIRST_FRAME_TIMEOUT_S,
                sleep: Callable[[float], None] = time.sleep) -> None:
    """Start the stream and wait (bounded) for the first good frame; tare on it if asked."""
    sensor.start_streaming()
    deadline = time.monotonic() + timeout_s
    while not sensor.poll():
        if time.monotonic() >= deadline:
            c = sensor.counters
            raise Ft300Error(
                f"{sensor.name}: no valid frame within {timeout_s:g} s of starting the stream "
                f"({c.bytes_received} bytes, {c.frames_corrupt} bad frames); check the port "
                f"and wiring, or set ft300.enabled = false to run sensorless")
        sleep(0.01)
    if tare:
        sensor.zero()


def _shutdown(sensor: Ft300) -> None:
    with contextlib.suppress(Ft300Error):  # the port is gone: closing is all that is left
        sensor.stop_streaming()
    sensor.close()


__all__ = ["FIRST_FRAME_TIMEOUT_S", "SENSORLESS_KT_WARNING", "device_force_source", "start_ft300"]
