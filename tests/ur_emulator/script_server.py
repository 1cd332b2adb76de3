"""Script server (port 30003): receives URScript text; a complete program (re)starts it.

A program is a top-level ``def name():`` ... ``end`` block (what ur_rtde's ScriptClient sends);
once its closing ``end`` (at column 0) has arrived, the controller starts it. Lines outside such
a block are primary commands (``stopl(1)``, ``textmsg(...)``): logged, ``stopl``/``stopj``
honoured, otherwise ignored. Nothing is streamed back (a real port 30003 streams the realtime
state, which ur_rtde never reads).
"""

from __future__ import annotations

import re
import socket

from .service import Service, recv_some


class ScriptServer(Service):
    name = "script"

    def __init__(self, ctl, host: str, port: int = 30003) -> None:
        super().__init__(ctl, host, port)

    def serve(self, cid: int, conn: socket.socket) -> None:
        buf = ""
        while True:
            buf += recv_some(conn).decode(errors="replace")
            buf = self._consume(cid, buf)

    def _consume(self, cid: int, buf: str) -> str:
        while True:
            stripped = buf.lstrip()
            if not stripped:
                return ""
            if re.match(r"(def|sec)\s+\w+\s*\(", stripped):
                m = re.search(r"^end[ \t]*(\r?\n|$)", stripped, flags=re.M)
                if not m or (m.group(1) == "" and not stripped.endswith("end")):
                    return buf
                text, buf = stripped[:m.end()], stripped[m.end():]
                with self.ctl.lock:
                    self.ctl.upload_script(text)
                continue
            if "\n" not in stripped:
                return buf
            line, buf = stripped.split("\n", 1)
            self._primary(cid, line.strip())

    def _primary(self, cid: int, line: str) -> None:
        ctl = self.ctl
        ctl.log("script_command", conn=cid, line=line)
        m = re.match(r"^(stopl|stopj)\(\s*([-+0-9.eE]+)", line)
        if m:
            with ctl.lock:
                if ctl.moving():
                    ctl.motion.stop(ctl.now(), float(m.group(2)))
