"""An operator at a command: the real ``npmo`` command in its own process (its own process group,
as at a terminal), its output read as it comes, answers typed at its prompts. Standard input is a
pipe, or with ``tty=True`` a pseudo-terminal (for commands that confirm only at a terminal)."""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import sys
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class Operator:
    """``npmo *args`` with stdout and stderr read together; stdin a pipe or (``tty``) a pseudo-terminal."""

    def __init__(self, *args: str, tty: bool = False) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.master = None
        if tty:
            self.master, slave = pty.openpty()
            stdin = slave
        else:
            stdin = subprocess.PIPE
        # Ctrl-C at its default, as in a terminal's foreground job: a test run started in the background
        # (``pytest &``) ignores SIGINT, the child would inherit that, and Python keeps it ignored
        self.proc = subprocess.Popen([sys.executable, "-m", "npmo.runtime.cli", *args], cwd=REPO, env=env, stdin=stdin,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                                     preexec_fn=_default_sigint)
        if tty:
            os.close(slave)
            threading.Thread(target=self._drain_echo, daemon=True).start()
        self.output = ""
        threading.Thread(target=self._read, daemon=True).start()

    def _drain_echo(self) -> None:
        while True:
            try:
                if not os.read(self.master, 4096):
                    return
            except OSError:
                return

    def _read(self) -> None:
        while True:
            chunk = os.read(self.proc.stdout.fileno(), 4096)
            if not chunk:
                return
            self.output += chunk.decode(errors="replace")

    def expect(self, text: str, timeout_s: float = 90.0) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.output:
            if time.monotonic() > deadline or self.proc.poll() is not None:
                time.sleep(0.3)
                if text in self.output:
                    return
                raise AssertionError(f"never printed {text!r}; output:\n{self.output}")
            time.sleep(0.02)

    def type(self, line: str) -> None:
        if self.master is not None:
            os.write(self.master, line.encode() + b"\n")
        else:
            self.proc.stdin.write(line.encode() + b"\n")
            self.proc.stdin.flush()

    def finish(self, timeout_s: float = 180.0) -> int:
        if self.master is None and self.proc.stdin:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
        code = self.proc.wait(timeout_s)
        time.sleep(0.1)
        if self.master is not None:
            os.close(self.master)
        return code
