"""Errors raised by device drivers. Every message says what failed and what to do."""

from __future__ import annotations


class DriverError(RuntimeError):
    """Base class of every device error."""


class ConfigError(DriverError, ValueError):
    """A device or cell configuration is invalid; the message names the field."""


class MissingDependency(DriverError, ImportError):
    """A hardware SDK or optional package is not installed."""


class ConnectionLost(DriverError, ConnectionError):
    """The device does not answer, or stopped answering."""


class NotActivated(DriverError):
    """A motion command reached an arm that is not connected and activated."""


class ArmFault(DriverError):
    """The arm reported a fault (e-stop, collision, limit...). ``code`` is the vendor code."""

    def __init__(self, message: str, code: int = -1):
        super().__init__(message)
        self.code = code


class CommandRejected(DriverError, ValueError):
    """A command was malformed (wrong shape, not finite, bad period) and nothing was sent."""


class FrameTimeout(DriverError, TimeoutError):
    """No new camera frame arrived within the timeout."""
