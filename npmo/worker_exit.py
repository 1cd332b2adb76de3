"""Benchmark workers that end with their parent: a pool's workers are stopped by the pool when the
parent exits normally or on Ctrl-C, but a parent killed by a signal (SIGTERM from a job runner, a
CI timeout) runs no cleanup, and its spawned workers went on simulating for minutes, orphaned.
On Linux each worker asks the kernel for SIGTERM when its parent dies (``PR_SET_PDEATHSIG``);
elsewhere this is a no-op and the pool's own cleanup is all there is."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def exit_with_parent() -> None:
    """Ask for SIGTERM when the process that started this one dies (a pool initializer)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before the request took effect
        os.kill(os.getpid(), signal.SIGTERM)
