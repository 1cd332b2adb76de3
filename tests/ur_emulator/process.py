"""The emulator in a child process (multiprocessing spawn), driven over a pipe.

ur_rtde's constructors hold the GIL while they wait for the controller, so a server living in
the test process would freeze with them: the servers and the stepping thread live in a child
process, and the parent only talks to it through ``EmulatedController``'s pipe.
"""

from __future__ import annotations

import multiprocessing
import threading
import time
import traceback

from .hosts import check_loopback, pick_loopback_host

INJECTIONS = ("protective_stop", "drop", "silent", "stall", "script_fault", "contact", "clear")


def _child_main(conn, host: str, options: dict) -> None:
    import numpy as np

    from .controller import Controller
    from .dashboard_server import DashboardServer
    from .rtde_server import RTDEServer
    from .script_server import ScriptServer

    try:
        ctl = Controller(
            initial_pose=options.get("initial_pose"),
            controller_version=options.get("controller_version", (5, 11, 1, 108318)),
            frequency=options.get("frequency"),
            unlock_delay_s=options.get("unlock_delay_s", 5.0),
            joint_model=options.get("joint_model", True),
            remote_control=options.get("remote_control", True),
            measured_lag_s=options.get("measured_lag_s", 0.0),
            event_log_path=options.get("event_log_path"),
        )
        servers = {
            "rtde": RTDEServer(ctl, host, 30004, max_protocol_version=options.get("rtde_version", 2),
                               in_use=tuple(options.get("in_use", ()))),
            "dashboard": DashboardServer(ctl, host, 29999),
            "script": ScriptServer(ctl, host, 30003),
        }
        for s in servers.values():
            s.bind()
    except OSError as exc:
        conn.send(("bind_error", f"{exc}"))
        return
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return

    def set_silent(on: bool = True, services=("rtde", "dashboard", "script")) -> None:
        for name in services:
            servers[name].silent = bool(on)
        ctl.log("fault", fault="silent", on=bool(on), services=list(services))

    def drop(services=("rtde", "dashboard"), refuse_s: float = 0.0) -> None:
        counts = {name: servers[name].drop(refuse_s) for name in services}
        ctl.log("fault", fault="drop", services=list(services), refuse_s=refuse_s, closed=counts)

    def stall(on: bool = True, duration_s: float | None = None) -> None:
        servers["rtde"].stalled = bool(on)
        ctl.log("fault", fault="stall", on=bool(on), duration_s=duration_s)
        if on and duration_s:
            ctl.schedule(duration_s, "stall", on=False)

    def contact(newtons: float = 0.0) -> None:
        ctl.tcp_force = np.array([0.0, 0.0, float(newtons), 0.0, 0.0, 0.0])
        ctl.log("fault", fault="contact", newtons=float(newtons))

    ctl.hooks.update({"drop": drop, "stall": stall, "silent": set_silent, "contact": contact})
    if options.get("silent"):
        set_silent(True)
    stop = threading.Event()

    def stepper() -> None:
        period = 1.0 / ctl.frequency
        nxt = time.monotonic()
        while not stop.is_set():
            ctl.tick()
            nxt += period
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.1:
                nxt = time.monotonic()

    threading.Thread(target=stepper, name="stepper", daemon=True).start()
    for s in servers.values():
        s.start()
    ctl.log("listening", host=host, ports=[30004, 29999, 30003], frequency=ctl.frequency, version=list(ctl.version))
    conn.send(("ready", host))

    def inject(kind: str, after_s: float = 0.0, **kw):
        if kind == "protective_stop":
            if kw.get("at_fraction") is not None:
                with ctl.lock:
                    ctl.arm_protective_stop_at_fraction(kw["at_fraction"])
                    ctl.log("fault_armed", fault="protective_stop", at_fraction=kw["at_fraction"])
                return True
            kind_kw = {"reason": kw.get("reason", "injected")}
        elif kind == "script_fault":
            with ctl.lock:
                ctl.script_fault = kw.get("mode")
                if kw.get("mode") == "no_answer" and ctl.program is not None:
                    ctl.program.hung = True
                ctl.log("fault", fault="script_fault", mode=kw.get("mode"))
            return True
        elif kind == "clear":
            with ctl.lock:
                ctl.script_fault = None
                servers["rtde"].stalled = False
                for s in servers.values():
                    s.silent = False
                ctl.log("fault", fault="cleared")
            return True
        else:
            kind_kw = kw
        if kind not in INJECTIONS:
            raise ValueError(f"unknown injection {kind!r}")
        with ctl.lock:
            if after_s and after_s > 0:
                ctl.schedule(after_s, kind, **kind_kw)
                ctl.log("fault_armed", fault=kind, after_s=after_s)
            elif kind == "protective_stop":
                ctl.protective_stop(kind_kw["reason"])
            else:
                ctl.hooks[kind](**kind_kw)
        return True

    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break
            op = msg[0]
            try:
                if op == "stop":
                    conn.send(("ok", None))
                    break
                if op == "state":
                    result = ctl.state()
                elif op == "events":
                    result = ctl.events(msg[1])
                elif op == "inject":
                    result = inject(msg[1], **msg[2])
                elif op == "scripts":
                    with ctl.lock:
                        result = list(ctl.scripts)
                else:
                    raise ValueError(f"unknown request {op!r}")
                conn.send(("ok", result))
            except Exception as exc:
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        stop.set()
        for s in servers.values():
            s.close()


class EmulatorError(RuntimeError):
    pass


class EmulatedController:
    """A UR controller emulator on a loopback address, in a child process.

    ``with EmulatedController() as emu:`` starts it on a free 127.x.y.z (``emu.host``; the UR
    ports 30004 RTDE, 29999 dashboard and 30003 script are fixed) and stops it on exit.

    Options: ``initial_pose`` (UR pose vector or 4 x 4, TCP in base; default the UR3 home
    configuration's flange), ``controller_version`` ((5, 11, 1, 108318) e-Series, 500 Hz; (3, 15,
    7, 106331) CB3, 125 Hz), ``frequency`` (override the control rate), ``rtde_version`` (the
    highest RTDE protocol version accepted, 2), ``unlock_delay_s`` (5.0: protective stops cannot
    be unlocked sooner), ``silent`` (start as a silent server), ``remote_control`` (the answer to
    ``is in remote control``), ``in_use`` (input names held by a "fieldbus": answered ``IN_USE``),
    ``joint_model`` (track actual_q with the UR3 model), ``measured_lag_s`` (actual pose lags the
    target by this much), ``event_log_path`` (also append every event to this file as JSON
    lines, flushed at once: readable while a client call blocks the test process).
    """

    def __init__(self, host: str | None = None, *, initial_pose=None, controller_version=(5, 11, 1, 108318),
                 frequency: float | None = None, rtde_version: int = 2, unlock_delay_s: float = 5.0,
                 silent: bool = False, remote_control: bool = True, in_use=(), joint_model: bool = True,
                 measured_lag_s: float = 0.0, event_log_path: str | None = None,
                 start_timeout_s: float = 30.0) -> None:
        if host is not None:
            check_loopback(host)
        import numpy as np

        self._requested_host = host
        self.host: str | None = None
        self.options = {
            "initial_pose": None if initial_pose is None else np.asarray(initial_pose, dtype=float).tolist(),
            "controller_version": tuple(controller_version), "frequency": frequency,
            "rtde_version": rtde_version, "unlock_delay_s": unlock_delay_s, "silent": silent,
            "remote_control": remote_control, "in_use": tuple(in_use), "joint_model": joint_model,
            "measured_lag_s": measured_lag_s, "event_log_path": event_log_path,
        }
        self.start_timeout_s = start_timeout_s
        self._proc = None
        self._conn = None
        self._lock = threading.Lock()

    # ---- lifecycle
    def start(self) -> "EmulatedController":
        ctx = multiprocessing.get_context("spawn")
        for _ in range(5):
            host = self._requested_host or pick_loopback_host()
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_child_main, args=(child, host, self.options), daemon=True,
                               name=f"ur-emulator-{host}")
            proc.start()
            child.close()
            if not parent.poll(self.start_timeout_s):
                proc.kill()
                raise EmulatorError("the UR emulator did not come up in time")
            try:
                status, info = parent.recv()
            except EOFError:
                status, info = "error", f"the child process exited (exit code {proc.exitcode})"
            if status == "ready":
                self.host, self._proc, self._conn = host, proc, parent
                return self
            proc.join(5)
            if status == "bind_error" and self._requested_host is None:
                continue
            raise EmulatorError(f"the UR emulator failed to start on {host}: {info}")
        raise EmulatorError("no loopback address could be bound for the UR emulator")

    def stop(self) -> None:
        if self._proc is None:
            return
        try:
            with self._lock:
                self._conn.send(("stop",))
                if self._conn.poll(5):
                    self._conn.recv()
        except (OSError, EOFError, BrokenPipeError):
            pass
        self._proc.join(5)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(5)
        self._conn.close()
        self._proc = None

    def __enter__(self) -> "EmulatedController":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _call(self, *msg):
        if self._proc is None:
            raise EmulatorError("the UR emulator is not running")
        with self._lock:
            self._conn.send(msg)
            if not self._conn.poll(10):
                raise EmulatorError(f"the UR emulator did not answer {msg[0]!r}")
            status, result = self._conn.recv()
        if status != "ok":
            raise EmulatorError(result)
        return result

    # ---- observation
    def state(self) -> dict:
        """TCP pose and speed, q, moving, tcp offset, safety mode / bits, robot mode, runtime state,
        program running, the control-ready register and async progress word, uploads count."""
        return self._call("state")

    def events(self, since: int = 0, kind: str | None = None) -> list[dict]:
        """The event log (emulator time ``t`` in s): connections, recipes, data, commands with
        their ids and registers, dashboard lines and replies, script uploads, motions, faults."""
        ev = self._call("events", since)
        return [e for e in ev if kind is None or e["kind"] == kind]

    def scripts(self) -> list[str]:
        """Every script text uploaded on port 30003, in order."""
        return self._call("scripts")

    def wait_for(self, predicate, timeout_s: float = 5.0, interval_s: float = 0.02) -> dict:
        """Poll ``state()`` until ``predicate(state)``; returns that state (TimeoutError otherwise)."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.state()
            if predicate(st):
                return st
            if time.monotonic() > deadline:
                raise TimeoutError(f"emulator state did not reach the condition: {st}")
            time.sleep(interval_s)

    # ---- faults
    def inject(self, kind: str, **kw) -> None:
        """Generic injection: ``kind`` one of ``INJECTIONS``; see the named helpers."""
        self._call("inject", kind, kw)

    def inject_protective_stop(self, after_s: float = 0.0, at_fraction: float | None = None) -> None:
        """Protective stop now, after ``after_s``, or once the next (or current) move has covered
        ``at_fraction`` of its path: the TCP halts, safety bits/mode show the stop, the program ends."""
        self.inject("protective_stop", after_s=after_s, at_fraction=at_fraction)

    def inject_drop(self, services=("rtde", "dashboard"), refuse_s: float = 0.0, after_s: float = 0.0) -> None:
        """Close every connection of ``services`` (any of rtde, dashboard, script), now or after
        ``after_s``; with ``refuse_s`` new connects are refused that long."""
        self.inject("drop", services=tuple(services), refuse_s=refuse_s, after_s=after_s)

    def inject_silent(self, on: bool = True, services=("rtde", "dashboard", "script")) -> None:
        """New connections are accepted and never answered (existing ones keep working)."""
        self.inject("silent", on=on, services=tuple(services))

    def inject_stall(self, on: bool = True, duration_s: float | None = None, after_s: float = 0.0) -> None:
        """RTDE data packages stop (sockets stay open); ``duration_s`` resumes them later."""
        self.inject("stall", on=on, duration_s=duration_s, after_s=after_s)

    def inject_script_fault(self, mode: str = "no_answer") -> None:
        """``no_answer``: the running (and any later) script stops answering commands;
        ``no_start``: uploaded scripts never start. ``clear_faults()`` ends both."""
        if mode not in ("no_answer", "no_start"):
            raise ValueError("mode is 'no_answer' or 'no_start'")
        self.inject("script_fault", mode=mode)

    def inject_contact_force(self, newtons: float, after_s: float = 0.0) -> None:
        """The TCP force reads ``newtons`` along base z (as a collision would show it), now or after
        ``after_s``; 0 ends it. The emulated arm itself does not react: the client must."""
        self.inject("contact", newtons=float(newtons), after_s=after_s)

    def clear_faults(self) -> None:
        """Script faults, stall and silence off (a protective stop is unlocked from the dashboard)."""
        self.inject("clear")
