"""Dashboard server (port 29999): line commands answered like PolyScope does.

Greeting ``Connected: Universal Robots Dashboard Server``, then one reply line per command line.
Unknown commands get ``could not understand: '<line>'``.
"""

from __future__ import annotations

import socket

from .controller import (
    ROBOT_MODE_IDLE,
    ROBOT_MODE_NAMES,
    ROBOT_MODE_POWER_OFF,
    ROBOT_MODE_RUNNING,
    RUNTIME_PAUSED,
    RUNTIME_PLAYING,
    SAFETY_MODE_NAMES,
    SAFETY_MODE_NORMAL,
)
from .service import Service, recv_some

GREETING = "Connected: Universal Robots Dashboard Server"
_BUILD_DATES = {5: "(Mar 22 2021)", 3: "(Dec 01 2021)"}


class DashboardServer(Service):
    name = "dashboard"

    def __init__(self, ctl, host: str, port: int = 29999) -> None:
        super().__init__(ctl, host, port)

    def version_text(self) -> str:
        v = self.ctl.version
        full = ".".join(str(x) for x in (list(v) + [0, 0, 0, 0])[:4])
        return f"URSoftware {full} {_BUILD_DATES.get(v[0], '')}".strip()

    def serve(self, cid: int, conn: socket.socket) -> None:
        conn.sendall((GREETING + "\n").encode())
        buf = b""
        while True:
            buf += recv_some(conn, 4096)
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode(errors="replace").strip("\r")
                reply, close = self.answer(line)
                self.ctl.log("dashboard", conn=cid, line=line, reply=reply)
                conn.sendall((reply + "\n").encode())
                if close:
                    return

    def answer(self, line: str) -> tuple[str, bool]:
        ctl = self.ctl
        cmd = line.strip()
        low = cmd.lower()
        e = ctl.e_series
        with ctl.lock:
            name = ctl.loaded_program or "<unnamed>"
            if low == "quit":
                return "Disconnected", True
            if low == "shutdown":
                return "Shutting down", True
            if low in ("polyscopeversion", "version"):
                return self.version_text(), False
            if low == "robotmode":
                return f"Robotmode: {ROBOT_MODE_NAMES.get(ctl.robot_mode, 'UNKNOWN')}", False
            if low == "safetymode":
                return f"Safetymode: {SAFETY_MODE_NAMES.get(ctl.safety_mode, 'UNKNOWN')}", False
            if low == "safetystatus":
                return f"Safetystatus: {SAFETY_MODE_NAMES.get(ctl.safety_mode, 'UNKNOWN')}", False
            if low == "programstate":
                state = {RUNTIME_PLAYING: "PLAYING", RUNTIME_PAUSED: "PAUSED"}.get(ctl.runtime_state, "STOPPED")
                return f"{state} {name}", False
            if low == "running":
                return f"Program running: {'true' if ctl.program_running() else 'false'}", False
            if low == "is in remote control" and (e and ctl.version[:2] >= (5, 6)):
                return ("true" if ctl.remote_control else "false"), False
            if low == "get serial number" and e:
                return "20185500001", False
            if low == "get robot model":
                return "UR3", False
            if low == "get loaded program":
                return (f"Loaded program: {ctl.loaded_program}" if ctl.loaded_program else "No program loaded"), False
            if low == "isprogramsaved":
                return f"true {name}", False
            if low.startswith("load ") and not low.startswith("load installation"):
                path = cmd[5:].strip()
                if ctl.program_running():
                    return f"Error while loading program: {path}", False
                if not path.endswith(".urp"):
                    return f"File not found: {path}", False
                ctl.loaded_program = path
                ctl.log("program", state="loaded", file=path)
                return f"Loading program: {path}", False
            if low == "play":
                if ctl.safety_mode != SAFETY_MODE_NORMAL or ctl.robot_mode != ROBOT_MODE_RUNNING:
                    return "Failed to execute: play", False
                if ctl.runtime_state == RUNTIME_PAUSED:
                    ctl.resume_program()
                    return "Starting program", False
                if ctl.runtime_state == RUNTIME_PLAYING:
                    return "Starting program", False
                if ctl.loaded_program is None:
                    return "Failed to execute: play", False
                ctl.opaque_program = True
                ctl.runtime_state = RUNTIME_PLAYING
                ctl.log("program", state="started", file=ctl.loaded_program)
                return "Starting program", False
            if low == "pause":
                return ("Pausing program" if ctl.pause_program() else "Failed to execute: pause"), False
            if low == "stop":
                # answered "Stopped" when nothing runs too: ur_rtde 1.6.5 raises on any other reply
                # right after stopScript() (reconnect / reuploadScript), which works on real robots
                ctl.end_program("dashboard stop")
                return "Stopped", False
            if low == "unlock protective stop":
                ok, text = ctl.unlock_protective_stop()
                return text, False
            if low == "close safety popup":
                return "closing safety popup", False
            if low == "close popup":
                return "closing popup", False
            if low.startswith("popup "):
                return "showing popup", False
            if low == "power on":
                if ctl.robot_mode == ROBOT_MODE_POWER_OFF:
                    ctl.robot_mode = ROBOT_MODE_IDLE
                return "Powering on", False
            if low == "power off":
                ctl.end_program("power off")
                ctl.robot_mode = ROBOT_MODE_POWER_OFF
                return "Powering off", False
            if low == "brake release":
                if ctl.robot_mode in (ROBOT_MODE_IDLE, ROBOT_MODE_RUNNING):
                    ctl.robot_mode = ROBOT_MODE_RUNNING
                return "Brake releasing", False
            if low == "restart safety":
                ctl.end_program("restart safety")
                ctl.safety_mode = SAFETY_MODE_NORMAL
                ctl.safety_bits = 1
                ctl.robot_mode = ROBOT_MODE_POWER_OFF
                return "Restarting safety", False
            if low.startswith("addtolog "):
                return "Added log message", False
            if low.startswith("setuserrole "):
                return f"Setting user role: {cmd.split(' ', 1)[1]}", False
            if low == "get operational mode" and e:
                return "NONE", False
            return f"could not understand: '{line}'", False
