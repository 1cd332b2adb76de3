"""The ``rerun`` command-line tool as npmo's own checks run it (``rerun rrd verify``).

npmo runs it with a configuration folder of its own (``<environment>/npmo-rerun-config``, where
``rerun analytics disable``, rerun's documented opt-out, was run once): rerun's first-run analytics
banner stays out of dry runs and benchmarks, and npmo's checks send no usage data. The user's own
rerun (the viewer ``npmo replay`` opens, or ``rerun`` typed in a shell) keeps the user's settings.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

CONFIG_FOLDER = "npmo-rerun-config"


def has_display() -> bool:
    """Whether a native viewer has a display to open on (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> str | None:
    """The ``rerun`` executable installed with this Python's rerun-sdk, else one on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")


def quiet_environment() -> dict[str, str]:
    """The environment for npmo's own rerun commands: rerun's configuration in npmo's folder of
    this Python environment, analytics disabled there (made on first use)."""
    home = Path(sys.prefix) / CONFIG_FOLDER
    env = dict(os.environ, XDG_CONFIG_HOME=str(home))
    exe = rerun_executable()
    if exe and not (home / "rerun" / "analytics.json").exists():
        try:
            home.mkdir(parents=True, exist_ok=True)
            subprocess.run([exe, "analytics", "disable"], env=env, capture_output=True, timeout=60)
        except (OSError, subprocess.SubprocessError):
            pass  # a read-only environment: rerun then prints its banner once, nothing worse
    return env


def verify_recording(path: str) -> tuple[bool, str]:
    """``rerun rrd verify`` on ``path``: (readable, its last line of complaint when not)."""
    exe = rerun_executable()
    if exe is None:
        return False, "the rerun command was not found (next to this Python or on PATH)"
    try:
        done = subprocess.run([exe, "rrd", "verify", path], capture_output=True, text=True, timeout=120,
                              env=quiet_environment())
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, str(exc)
    lines = (done.stderr or done.stdout).strip().splitlines()
    return done.returncode == 0, (lines[-1] if lines and done.returncode else "")
