"""The one error type of hand-eye calibration: its message is one line, meant for the operator."""


class CalibrationError(RuntimeError):
    """Calibration could not give a trustworthy result (or a calibration file is unusable).

    The message says what failed and, where it can, what to change; it is one line."""
