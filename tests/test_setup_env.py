"""``scripts/setup-env.sh``: the README's scripts that source it fail fast; a person who sources it
in an interactive shell keeps that shell's options (no errexit that would close it at the next
failing command), and a failed set-up returns instead of exiting."""

from __future__ import annotations

import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _bash(flags: list[str], script: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", *flags, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=900,
                          env={**os.environ, **(env or {})})


def test_an_interactive_shell_that_sources_it_keeps_its_options_and_survives_a_failing_command():
    out = _bash(["-i"], "source scripts/setup-env.sh; false; echo alive:$-; command -v npmo")
    opts = out.stdout.split("alive:")[1].split()[0]
    assert "e" not in opts and "u" not in opts, opts
    assert "/.venv/bin/npmo" in out.stdout


def test_a_failed_set_up_returns_to_an_interactive_shell_and_ends_a_script():
    bad = {"NPMO_PYTHON": "/bin/false"}  # not a Python 3.11
    interactive = _bash(["-i"], "source scripts/setup-env.sh; echo rc:$?", bad)
    assert "rc:1" in interactive.stdout and "set-up failed" in interactive.stderr
    script = _bash([], "source scripts/setup-env.sh; echo not-reached", bad)
    assert script.returncode != 0 and "not-reached" not in script.stdout


def test_a_script_that_sources_it_fails_fast():
    out = _bash([], "source scripts/setup-env.sh; false; echo not-reached")
    assert out.returncode != 0 and "not-reached" not in out.stdout
