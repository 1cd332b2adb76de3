"""The ``npmo`` command line: one entry point, one subcommand per job, ``--help`` on each.

Each subcommand lives in its own module under ``runtime/commands/`` exposing
``register(subparsers)``, which adds its parser and sets ``func`` (args -> exit code).
A user's mistake (bad file, bad option value) raises :class:`UsageError` or one of the
project's validation errors and is printed as one line with exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from npmo.drivers.errors import DriverError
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
USER_ERRORS: tuple[type[BaseException], ...] = (UsageError, ProblemError, DriverError, FileNotFoundError, IsADirectoryError,
                                               PermissionError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="npmo",
        description="Non-prehensile multi-object rearrangement: plan, benchmark and run pushes.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(f"npmo.runtime.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
