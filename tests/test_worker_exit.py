"""A benchmark worker ends when its parent is killed (npmo.worker_exit)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")

PARENT = textwrap.dedent("""
    import subprocess, sys, time
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1]])
    print(child.pid, flush=True)
    time.sleep(60)
""")
CHILD = "from npmo.worker_exit import exit_with_parent; import time; exit_with_parent(); time.sleep({0})"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is not running
        return f.read().split(")")[-1].split()[0] != "Z"


def _orphan_lives(child_code: str) -> bool:
    """Start a parent that starts a child running ``child_code``, SIGKILL the parent, and say whether
    the child still runs a second later."""
    parent = subprocess.Popen([sys.executable, "-c", PARENT, child_code], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    child = int(parent.stdout.readline())
    time.sleep(1.5)  # the child has imported and asked
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and _alive(child):
        time.sleep(0.1)
    alive = _alive(child)
    if alive:
        os.kill(child, signal.SIGKILL)
    return alive


def test_a_worker_ends_when_its_parent_is_killed():
    assert not _orphan_lives(CHILD.format(30))


def test_control_without_it_the_orphan_runs_on():
    assert _orphan_lives("import time; time.sleep(30)")
