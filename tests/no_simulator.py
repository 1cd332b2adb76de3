"""Python code run in its own process with the simulator made unimportable, for the tests that the
real-robot path needs no MuJoCo: ``mujoco`` and ``npmo.sim_backend`` raise ImportError from a
``sys.meta_path`` finder installed before any npmo import, every attempt is counted, and at exit
the process prints ``SIMULATOR: [...]`` (the attempts and any such module loaded, JSON) to stderr."""

from __future__ import annotations

import json
import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_BLOCKER = r'''
import atexit, json, sys

BLOCKED = ("mujoco", "npmo.sim_backend")
attempts = []


def _simulator(name):
    return any(name == b or name.startswith(b + ".") for b in BLOCKED)


class _NoSimulator:
    def find_spec(self, name, path=None, target=None):
        if _simulator(name):
            attempts.append(name)
            raise ImportError(f"{name} is blocked: the real-robot path must not import the simulator")
        return None


sys.meta_path.insert(0, _NoSimulator())
atexit.register(lambda: print("SIMULATOR:", json.dumps(sorted(set(attempts) | {m for m in sys.modules if _simulator(m)})),
                              file=sys.stderr, flush=True))
'''

_CLI = _BLOCKER + r'''
from npmo.runtime.cli import main

sys.exit(main(sys.argv[1:]))
'''


def simulator_imports(stderr: str) -> list[str] | None:
    """The simulator modules the process tried to import or had loaded (None: it never said)."""
    for line in stderr.splitlines():
        if line.startswith("SIMULATOR: "):
            return json.loads(line[len("SIMULATOR: "):])
    return None


def run_python(code: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter with the simulator blocked."""
    return subprocess.run([sys.executable, "-c", _BLOCKER + code], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout_s)


def run_npmo(*args: str, input: str | None = None, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    """``npmo *args`` in a fresh interpreter with the simulator blocked (``input`` typed on stdin)."""
    return subprocess.run([sys.executable, "-c", _CLI, *args], cwd=REPO, capture_output=True, text=True,
                          input=input, timeout=timeout_s)
