"""A training loop's progress: one tick per finished epoch, iteration or round."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator


@contextlib.contextmanager
def progress_ticks(show: bool, total: int, initial: int, desc: str, unit: str) -> Iterator[Callable[..., None]]:
    """``tick(**figures)`` after each step: a tqdm bar on stderr showing ``figures`` when ``show``,
    else nothing; the bar is closed however the loop ends."""
    if not show:
        yield lambda **figures: None
        return
    from tqdm import tqdm

    bar = tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True)

    def tick(**figures: str) -> None:
        bar.update(1)
        bar.set_postfix(**figures)

    try:
        yield tick
    finally:
        bar.close()
