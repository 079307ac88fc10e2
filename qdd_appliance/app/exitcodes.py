"""The ``qdd`` exit codes, and which error maps to which."""

from __future__ import annotations

from ..errors import BusError, ConfigError, QddError
from ..hardware.ft300 import Ft300Error

EXIT_OK = 0
EXIT_TRIPPED = 1  # tripped or faulted: force limit, motor fault, status timeout, other errors
EXIT_CONFIG = 2  # configuration or usage error (click's own usage errors are 2 as well)
EXIT_BUS = 3  # the CAN bus (or the FT300's serial port) cannot be used
#: qdd safe-stop: the zero frames went out, but no status from the motor confirmed zero
#: current (no answer: unpowered, another bus; or a current that stayed up)
EXIT_NOT_CONFIRMED = 7


def exit_code(exc: QddError) -> int:
    if isinstance(exc, ConfigError):
        return EXIT_CONFIG
    if isinstance(exc, BusError | Ft300Error):
        return EXIT_BUS
    return EXIT_TRIPPED


__all__ = ["EXIT_BUS", "EXIT_CONFIG", "EXIT_NOT_CONFIRMED", "EXIT_OK", "EXIT_TRIPPED",
           "exit_code"]
