"""A loopback emulator of a UR controller (CB3 / e-Series) for the real ur_rtde 1.6.5 clients.

(Full documentation below is completed with the implementation.)
"""

from .process import INJECTIONS, EmulatedController, EmulatorError

__all__ = ["EmulatedController", "EmulatorError", "INJECTIONS"]
