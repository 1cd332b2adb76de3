"""One ur_rtde client object alive in its own child process, every call under a hard watchdog.

Why a process and not a thread: ur_rtde 1.6.5's constructors block forever on a controller that
accepts a connection but never answers, and they hold the GIL while they do (measured: a Python
thread beside a blocked ``RTDEReceiveInterface(...)`` never runs again), so no in-process timer
can fire. A path move can also wait without limit when the control script never restarts. In a
child process a stuck call costs nothing but the child: the parent waits on a pipe with a
deadline, and past it kills the child (its sockets close with it) and raises
:class:`ControllerTimeout`. Building fresh client objects in a fresh child is also the only
reconnect that proved safe: the control side's own reconnect loop, and ``reconnect()`` on top of
it, can crash the process that hosts them.

The parent never imports ur_rtde; only the child does. Calls are by method name with plain
arguments (lists, floats, bools) and plain results, so everything crosses the pipe pickled.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from npmo.quoting import shown

from .errors import ControllerTimeout, DriverError

KINDS = ("receive", "control")
ORPHAN_STOP_DECELERATION = 1.0  # m/s^2: stopL when the parent died mid-move (a UR3 safe value)


@dataclass(frozen=True)
class ClientSpec:
    """What to build in the child: ``kind`` receive (``RTDEReceiveInterface``) or control
    (``RTDEControlInterface``), at ``host``, at ``frequency`` Hz (-1: the controller's rate),
    with the receive side's ``variables`` (a short explicit list: less to parse, less to go stale)."""

    kind: str
    host: str
    frequency: float = -1.0
    variables: tuple[str, ...] = ()
    snapshot: tuple[str, ...] = ()  # receive getters answered together by the "snapshot" call
    log_path: str | None = None  # where the client's own console messages go (None: this process's console)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown ur_rtde client kind {shown(self.kind)} (known: {', '.join(KINDS)})")


def _build(spec: ClientSpec):
    if spec.kind == "receive":
        import rtde_receive

        return rtde_receive.RTDEReceiveInterface(spec.host, spec.frequency, list(spec.variables))
    import rtde_control

    return rtde_control.RTDEControlInterface(spec.host, spec.frequency)


def _serve(conn, spec: ClientSpec) -> None:
    """The child: build the client, answer ``(method, args)`` requests until told to close.

    Ctrl-C (and the hang-up of a closed terminal or ssh session) reaches the whole process
    group: the child ignores both, so that the parent, which handles them, can still stop the arm
    through this client. If the parent dies without saying "close" (killed, crashed, hung up), the
    control child stops the arm before it exits. Replies carry the request's number, so a reply
    the parent stopped waiting for (a watchdog, a Ctrl-C between send and receive) is never taken
    for the answer to a later call.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    if spec.log_path:  # ur_rtde prints reconnect chatter from C++: keep it out of the operator's console
        import os

        fd = os.open(spec.log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
    try:
        client = _build(spec)
    except Exception as exc:  # noqa: BLE001 -- reported to the parent as one line
        conn.send((0, "error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send((0, "ok", None))
    while True:
        try:
            seq, method, args = conn.recv()
        except (EOFError, OSError):  # the parent is gone without closing: leave the arm at rest
            if spec.kind == "control":
                _stop_orphaned(client)
            return
        try:
            if method == "snapshot":
                result = tuple(getattr(client, name)() for name in spec.snapshot)
            elif method == "close":
                client.disconnect()
                conn.send((seq, "ok", None))
                return
            else:
                result = getattr(client, method)(*args)
            conn.send((seq, "ok", result))
        except Exception as exc:  # noqa: BLE001
            conn.send((seq, "error", f"{type(exc).__name__}: {exc}"))


def _stop_orphaned(client) -> None:
    for call in (lambda: client.stopL(ORPHAN_STOP_DECELERATION), client.stopScript):
        try:
            call()
        except Exception:  # noqa: BLE001 -- nobody is left to tell; the next call may still work
            pass


class ControllerProcess:
    """The parent's handle: ``start`` builds the client, ``call`` asks it, ``close``/``kill`` end it.

    Thread-safe: calls are serialised by a lock, so a ``stopL`` from another thread waits at most
    one short call (path moves are started asynchronously, never waited on in the child).
    """

    def __init__(self, spec: ClientSpec) -> None:
        self.spec = spec
        self._lock = threading.RLock()  # kill() runs under it too, from a call's own watchdog
        self._seq = 0
        self._proc: mp.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self.started_in_s: float | None = None
        self._t_launch = 0.0

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive() and self._conn is not None

    def start(self, timeout_s: float) -> None:
        """Spawn the child and build the client; a client that has not answered within
        ``timeout_s`` (a silent or unreachable controller) is killed and ControllerTimeout raised."""
        self.launch()
        self.wait_ready(timeout_s)

    def launch(self) -> None:
        """Spawn the child, which starts building the client (``wait_ready`` collects the answer),
        so that several clients can come up side by side."""
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._t_launch = time.perf_counter()
        proc = ctx.Process(target=_serve, args=(child, self.spec), name=f"ur-rtde-{self.spec.kind}", daemon=True)
        proc.start()
        child.close()
        self._proc, self._conn = proc, parent

    def wait_ready(self, timeout_s: float) -> None:
        try:
            self._wait(0, timeout_s, f"connecting the RTDE {self.spec.kind} interface")
        except DriverError:
            self.kill()
            raise
        self.started_in_s = time.perf_counter() - self._t_launch

    def call(self, method: str, *args: Any, timeout_s: float) -> Any:
        """``client.method(*args)`` in the child; ControllerTimeout (child killed) past ``timeout_s``."""
        with self._lock:
            conn = self._conn
            if not self.alive or conn is None:
                raise DriverError(f"the RTDE {self.spec.kind} interface to {self.spec.host} is not running")
            self._seq += 1
            try:
                conn.send((self._seq, method, args))
            except (OSError, BrokenPipeError) as exc:
                self.kill()
                raise DriverError(f"the RTDE {self.spec.kind} interface to {self.spec.host} ended: {exc}") from None
            return self._wait(self._seq, timeout_s, f"{method}()")

    def _wait(self, seq: int, timeout_s: float, what: str) -> Any:
        """The reply to request ``seq``; replies to earlier requests nobody waited for are dropped."""
        conn = self._conn
        if conn is None:
            raise DriverError(f"the RTDE {self.spec.kind} interface to {self.spec.host} is not running")
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                ready = conn.poll(max(0.0, deadline - time.monotonic()))
                reply = conn.recv() if ready else None
                if reply is None or reply[0] == seq:
                    break
        except (EOFError, OSError):
            code = self._proc.exitcode if self._proc is not None else None
            self.kill()
            raise DriverError(f"the RTDE {self.spec.kind} interface to {self.spec.host} ended during {what} "
                              f"(child exit code {code})") from None
        if reply is None:
            self.kill()
            raise ControllerTimeout(f"{self.spec.host}: no answer to {what} within {timeout_s:g} s "
                                    f"(RTDE {self.spec.kind} interface stopped)")
        _, status, value = reply
        if status == "error":
            raise DriverError(f"{self.spec.host}: {what} failed: {value}")
        return value

    def close(self, timeout_s: float = 1.0) -> None:
        """Disconnect the client politely, then make sure the child is gone (idempotent)."""
        if self.alive:
            try:
                self.call("close", timeout_s=timeout_s)
            except DriverError:
                pass
        self.kill()

    def kill(self, grace_s: float = 0.3) -> None:
        """End the child: its pipe is closed first (a control child then stops the arm on its
        own, if it can still talk), then it is killed if it has not gone within ``grace_s``."""
        with self._lock:
            proc, conn = self._proc, self._conn
            self._proc = self._conn = None
        if conn is not None:
            try:
                conn.close()
            except OSError:
                pass
        if proc is not None:
            proc.join(timeout=grace_s)
            if proc.is_alive():
                proc.kill()
            proc.join(timeout=2.0)
