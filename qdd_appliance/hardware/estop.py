"""The hardware emergency stop: a normally-closed contact on one of the Pi's GPIO lines.

Wiring (docs/safety.md, "The hardware emergency stop"): the e-stop's normally-closed
contact between the GPIO line (``estop.gpio``, BCM numbering, 17 = header pin 11) and
ground (pin 9), the Pi's internal pull-up on the line. Closed (not pressed) the line
reads low; pressed, or with a cut wire or an unplugged connector, the pull-up takes it
high: a stop. So the failure of the wiring is a stop too.

The same button must also cut the motor's power in hardware (a safety relay or
contactor on the 24 V supply, category 0 stop), independent of this software: a
crashed or hung process cannot read a GPIO line. The software stop is the quicker and
gentler of the two (zero current within one control period, the motor backdrivable),
not the only one.

:class:`GpioEstop` reads the line with gpiozero (its edge callbacks run on gpiozero's
thread and set :attr:`GpioEstop.pressed`; the control loop reads that attribute each
tick, which costs nothing). The tests drive it through gpiozero's mock pin factory.
"""

from __future__ import annotations

from typing import Any, Protocol


class EstopInput(Protocol):
    """What the appliance reads each tick: True while the stop is pressed (or the line
    is broken)."""

    @property
    def pressed(self) -> bool: ...

    def close(self) -> None: ...


class GpioEstop:
    """A normally-closed e-stop contact to ground on BCM line ``gpio``, pulled up.
    ``pin_factory``: gpiozero's (None: the board's own; tests give a MockFactory)."""

    def __init__(self, gpio: int, *, pin_factory: Any = None) -> None:
        from gpiozero import DigitalInputDevice  # only where a line is read

        # pull_up: the line idles high (a stop); active = low = the contact closed
        self._line = DigitalInputDevice(gpio, pull_up=True, bounce_time=None,
                                        pin_factory=pin_factory)
        self.gpio = gpio
        self.pressed = not self._line.value
        self._line.when_deactivated = self._opened
        self._line.when_activated = self._closed

    def _opened(self) -> None:
        self.pressed = True

    def _closed(self) -> None:
        self.pressed = bool(not self._line.value)

    def close(self) -> None:
        self._line.close()


__all__ = ["EstopInput", "GpioEstop"]
