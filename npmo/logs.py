"""One logging set-up for npmo: the level from the command line (``-v``, ``--log-level``), records on
stderr, and, while a recorded session runs, a text log beside the recording (``FILE.rrd.log``) and
the same records in the rerun file (entity ``log``).

Modules log through ``logging.getLogger("npmo.<part>")``; nothing else configures handlers.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator
from typing import Protocol

LEVELS = ("debug", "info", "warning", "error")
FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
_STDERR_HANDLER_NAME = "npmo-stderr"


def package_logger() -> logging.Logger:
    return logging.getLogger("npmo")


def configure(level: str = "warning") -> None:
    """npmo's records at ``level`` and above on stderr (one handler, however often called); other
    libraries' loggers are left as they are."""
    if level not in LEVELS:
        raise ValueError(f"log level must be one of {', '.join(LEVELS)}, got {level!r}")
    logger = package_logger()
    logger.setLevel(logging.DEBUG)  # the handlers choose; the session's file takes INFO whatever stderr shows
    for handler in list(logger.handlers):
        if handler.get_name() == _STDERR_HANDLER_NAME:
            logger.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler.set_name(_STDERR_HANDLER_NAME)
    handler.setLevel(getattr(logging, level.upper()))
    handler.setFormatter(logging.Formatter(FORMAT))
    logger.addHandler(handler)
    logger.propagate = False


def level_of(verbose: int, log_level: str | None) -> str:
    """``--log-level`` where given, else warning, info for ``-v``, debug for ``-vv``."""
    if log_level:
        return log_level
    return LEVELS[max(0, 2 - min(verbose, 2))]


class TextSink(Protocol):
    def log_text(self, level: str, logger: str, text: str) -> None: ...


class RecordingHandler(logging.Handler):
    """npmo's records into a session recording (``SessionRecorder.log_text``)."""

    def __init__(self, sink: TextSink, level: int = logging.INFO):
        super().__init__(level)
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.sink.log_text(record.levelname, record.name, record.getMessage())
        except Exception:  # a closed recording must not break the session that logs
            self.handleError(record)


@contextlib.contextmanager
def session_logging(recording: str | None, sink: TextSink | None) -> Iterator[None]:
    """While a recorded session runs: INFO and above to ``<recording>.log`` and into the recording."""
    logger = package_logger()
    if logger.level == logging.NOTSET or logger.level > logging.INFO:
        logger.setLevel(logging.INFO)
    handlers: list[logging.Handler] = []
    if recording is not None:
        try:
            text = logging.FileHandler(f"{recording}.log", mode="x", encoding="utf-8", delay=False)
        except OSError as exc:  # a file of that name (never overwritten) or no room: the session goes on without it
            logger.warning("no text log beside the recording: %s: %s", f"{recording}.log", exc.strerror or exc)
        else:
            text.setLevel(logging.INFO)
            text.setFormatter(logging.Formatter(FORMAT))
            handlers.append(text)
    if sink is not None:
        handlers.append(RecordingHandler(sink))
    for handler in handlers:
        logger.addHandler(handler)
    try:
        yield
    finally:
        for handler in handlers:
            logger.removeHandler(handler)
            handler.close()
