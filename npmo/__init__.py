"""npmo: non-prehensile multi-object rearrangement runtime."""

__version__ = "0.1.0"
