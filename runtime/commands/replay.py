"""``npmo replay``: open a recorded session in the rerun viewer, or print its report (``--summary``)."""

from __future__ import annotations

import argparse
import subprocess
import sys

from npmo.quoting import cut
from npmo.runtime.commands._common import UsageError
from npmo.runtime.replay import RecordingError, check_recording, format_session, read_session


def register(sub) -> None:
    p = sub.add_parser("replay", help="open a recorded session (.rrd) in the rerun viewer, or print its report",
                       description="Open a recorded session in the rerun viewer; --summary prints a text report "
                                   "instead (no display needed).")
    p.add_argument("file", metavar="FILE.rrd", help="a session recording written by the runtime")
    p.add_argument("--summary", action="store_true",
                   help="print the session, one line per cycle, the outcome and the stage timings (default: open the viewer)")
    p.add_argument("--verify", action="store_true",
                   help="check the file with rerun rrd verify (rerun's analytics off for this check); exit 0 if it is "
                        "intact, 1 if not")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.runtime.rerun_cli import has_display, rerun_executable, verify_recording

    try:
        if args.verify:
            check_recording(args.file)
            intact, complaint = verify_recording(args.file)
            print(f"{args.file}: " + ("intact (rerun rrd verify)" if intact else f"damaged: {cut(complaint)}"))
            return 0 if intact else 1
        if args.summary:
            print(format_session(read_session(args.file)))
            return 0
        check_recording(args.file)  # before a viewer is started on it
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    if not has_display():
        print(f"npmo replay: no display (DISPLAY and WAYLAND_DISPLAY are unset) to open the viewer on; "
              f"use 'npmo replay {args.file} --summary' for a text report", file=sys.stderr)
        return 2
    viewer = rerun_executable()
    if viewer is None:
        raise UsageError("the rerun viewer executable was not found (next to this Python or on PATH)")
    return subprocess.call([viewer, str(args.file)])
