"""``npmo replay``: open a recorded session in the rerun viewer, or print its report (``--summary``)."""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from npmo.runtime.commands._common import UsageError
from npmo.runtime.replay import RecordingError, check_recording, format_session, read_session


def register(sub) -> None:
    p = sub.add_parser("replay", help="open a recorded session (.rrd) in the rerun viewer, or print its report",
                       description="Open a recorded session in the rerun viewer; --summary prints a text report "
                                   "instead (no display needed).")
    p.add_argument("file", metavar="FILE.rrd", help="a session recording written by the runtime")
    p.add_argument("--summary", action="store_true",
                   help="print the session, one line per cycle, the outcome and the stage timings (default: open the viewer)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        if args.summary:
            print(format_session(read_session(args.file)))
            return 0
        check_recording(args.file)  # before a viewer is started on it
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print(f"npmo replay: no display (DISPLAY and WAYLAND_DISPLAY are unset) to open the viewer on; "
              f"use 'npmo replay {args.file} --summary' for a text report", file=sys.stderr)
        return 2
    viewer = _viewer()
    if viewer is None:
        raise UsageError("the rerun viewer executable was not found (next to this Python or on PATH)")
    return subprocess.call([viewer, str(args.file)])


def _viewer() -> str | None:
    """The ``rerun`` executable installed with this Python's rerun-sdk, else one on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")
