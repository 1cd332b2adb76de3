"""What every benchmark result carries: Wilson intervals for its success rates, and its provenance
(the commit, package versions, host, cores and load it was measured on), so that a number in a
JSON file can be traced to the code and the machine that produced it."""

from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

# The packages whose versions change a benchmark's numbers (planner kernels, physics, perception, networks).
MEASURED_PACKAGES = ("numpy", "numba", "torch", "mujoco", "rerun-sdk", "open3d", "opencv-python-headless", "scipy",
                     "placo", "pin", "gymnasium")


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval (95 % by default) of a success rate: honest at 0 and n of n."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def strict_json(value):
    """``value`` with every non-finite float (NaN, infinity: a rate of nothing, a mean of no samples)
    as None, so that it is strict JSON (``json.dumps(..., allow_nan=False)`` accepts it)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    return value


def _git(*args: str) -> str | None:
    root = Path(__file__).resolve().parent.parent
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


_AT_START: dict | None = None  # the checkout when the command began (``capture_start``)


def _checkout() -> dict:
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": bool(status) if status is not None else None,
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def capture_start() -> None:
    """Note the checkout now, when a command begins: a long benchmark's result belongs to the code
    it started with, not to what the checkout holds when it ends (the command line calls this)."""
    global _AT_START
    _AT_START = _checkout()


def start_commit() -> str | None:
    """The commit the command began with (None outside a git checkout)."""
    return (_AT_START or _checkout())["commit"]


def provenance() -> dict:
    """Where and with what a result was measured. ``commit`` is None outside a git checkout (an
    installed wheel); ``dirty`` says whether the checkout had changes the commit does not hold;
    both as the command began where it noted that (``capture_start``), with the checkout at the
    time of writing beside them when it changed meanwhile."""
    import npmo

    versions: dict[str, str | None] = {}
    for name in MEASURED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    now = _checkout()
    start = _AT_START or now
    changed = {"checkout_at_write": now} if (now["commit"], now["dirty"]) != (start["commit"], start["dirty"]) else {}
    return {
        "npmo": npmo.__version__,
        "commit": start["commit"],
        "dirty": start["dirty"],
        "started_utc": start["utc"],
        **changed,
        "python": platform.python_version(),
        "packages": versions,
        "host": platform.node(),
        "platform": platform.platform(),
        "cores": os.cpu_count(),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "argv": sys.argv[1:],
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
