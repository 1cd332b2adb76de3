"""Jobs for the engine tests, in a module of their own so that worker processes import them by name."""

from __future__ import annotations

import os


def die_once(job: tuple[str, int]) -> int:
    """``value * 10``; the job with value 2 kills its worker process the first time it runs."""
    marker, value = job
    if value == 2 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)
    return value * 10


def fail_on_three(value: int) -> int:
    if value == 3:
        raise ValueError("job three is bad")
    return value
