"""The project's one exception hierarchy.

Every error raised by qdd-appliance code is a :class:`QddError` carrying a short,
stable ``code`` string. Foreign exceptions (python-can, tomllib, OS errors) are
converted at the boundary with ``raise ... from``.
"""

from __future__ import annotations


class QddError(Exception):
    """Base of every qdd-appliance error."""

    code = "qdd"

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class ConfigError(QddError):
    """A configuration file or value is invalid. ``key`` names what is wrong."""

    code = "config"

    def __init__(self, message: str, *, source: str = "", key: str = "") -> None:
        where = ":".join(p for p in (source, key) if p)
        super().__init__(f"{where}: {message}" if where else message)
        self.source = source
        self.key = key


class ProfileError(ConfigError):
    """A firmware profile is missing, unknown or invalid."""

    code = "profile"


class ProtocolError(QddError):
    """A CAN frame could not be encoded or decoded."""

    code = "protocol"


class EncodeError(ProtocolError):
    """A command value cannot be encoded (NaN, infinity, wrong type)."""

    code = "encode"


class DecodeError(ProtocolError):
    """A received frame is malformed or not the kind expected."""

    code = "decode"


class BusError(QddError):
    """The CAN bus could not be opened, written or read."""

    code = "bus"


class MotorError(QddError):
    """The motor reported a fault or stopped answering."""

    code = "motor"


class MotorFault(MotorError):
    """The motor's status frame carries a non-zero error code."""

    code = "motor-fault"

    def __init__(self, error_code: int, name: str) -> None:
        super().__init__(f"motor reports error {error_code}: {name}")
        self.error_code = error_code
        self.name = name


class StatusTimeout(MotorError):
    """No status frame arrived within the allowed time."""

    code = "status-timeout"


class TravelLimitError(MotorError):
    """A platform target outside its soft travel limits (refused: nothing was sent)."""

    code = "travel-limit"


class PlatformFault(MotorError):
    """The tissue platform's latched fault: it is stopped until an explicit reset."""

    code = "platform-fault"


class LinkError(QddError):
    """The remote link (MAVLink over zenoh) could not build, send or check a frame."""

    code = "link"


class FrameError(LinkError):
    """A MAVLink message or command field cannot be encoded or decoded."""

    code = "frame"


class SignatureError(LinkError):
    """MAVLink signing is misconfigured (a key that is not 32 bytes, a bad link id)."""

    code = "signature"


class CalibrationError(QddError):
    """A calibration did not finish: a guard or a signal stopped it (at zero current),
    or it gathered too little to fit."""

    code = "calibration"
