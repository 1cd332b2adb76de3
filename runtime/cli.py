"""The ``npmo`` command line: one entry point, one subcommand per job, ``--help`` on each.

Each subcommand lives in its own module under ``runtime/commands/`` exposing
``register(subparsers)``, which adds its parser and sets ``func`` (args -> exit code).
A user's mistake (bad file, bad option value) raises :class:`UsageError` or one of the
project's validation errors and is printed as one line with exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys
from typing import NoReturn

import npmo
from npmo import logs, results
from npmo.drivers.errors import DriverError
from npmo.journal import JournalError
from npmo.parallel import EngineError
from npmo.policies.problem import ProblemError
from npmo.runtime.commands._common import UsageError

COMMAND_MODULES = (
    "plan",
    "generate",
    "stats",
    "bench",
    "train",
    "calibrate",
    "capture_target",
    "sim",
    "replay",
    "run",
    "check_hardware",
    "config",
)


# Errors whose message is meant for the user as it stands.
# DriverError: a hardware fault the command did not handle itself (one line naming the device), never a traceback.
# EngineError: a Ray cluster that does not answer, Ray missing; JournalError: a journal of another run.
USER_ERRORS: tuple[type[BaseException], ...] = (UsageError, ProblemError, DriverError, EngineError, JournalError,
                                               FileNotFoundError, IsADirectoryError, PermissionError)


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line (what is wrong, and where the help is), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {usage_text(message)} (see {self.prog} --help)\n")


LONGEST_USAGE_ERROR = 300  # characters of argparse's message (it quotes the options given, whatever their size)


def usage_text(message: str) -> str:
    """argparse's message as one bounded, printable line: control characters escaped (an option
    given as an escape code must not drive the terminal), cut past ``LONGEST_USAGE_ERROR``."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in message)
    return text if len(text) <= LONGEST_USAGE_ERROR else text[:LONGEST_USAGE_ERROR - 4] + " ..."


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="npmo",
        description="Non-prehensile multi-object rearrangement: plan, benchmark and run pushes.",
    )
    parser.add_argument("--version", action="version", version=f"npmo {npmo.__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="npmo's log on stderr: -v info (cycle transitions, sessions), -vv debug")
    parser.add_argument("--log-level", choices=logs.LEVELS, help="npmo's log level on stderr (default warning)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(f"npmo.runtime.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logs.configure(logs.level_of(args.verbose, args.log_level))
    if args.command == "bench":  # its results name the code they were measured with
        results.capture_start()
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        if isinstance(exc, OSError) and exc.filename and exc.strerror is not None:
            message = f"{exc.strerror}: {exc.filename}"
        else:
            message = str(exc)
        print(f"npmo {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"npmo {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output went away (``npmo ... | head -1``)
        _silence_stdout()
        return 141  # 128 + SIGPIPE, as a shell reports a command its pipe closed
    except OSError as exc:
        if exc.errno not in DISK_ERRNOS:
            raise
        print(f"npmo {args.command}: error: {exc.strerror}" + (f": {exc.filename}" if exc.filename else ""),
              file=sys.stderr)
        return 2


DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG})  # a full or read-only disk: one line


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's own flush at exit does not raise again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
