"""Typed faults of the hardware interfaces."""


class DriverError(RuntimeError):
    """Base of every driver fault."""


class NotConnectedError(DriverError):
    """A call that needs a connection was made before connect() or after close()."""


class PathRejected(DriverError):
    """A path failed the safety checks before any motion; the arm did not move."""


class ControllerTimeout(DriverError):
    """The controller did not answer within the watchdog's limit."""
