"""The UR dashboard server (port 29999): text commands, one line each way, every read timed out.

A plain socket, not ur_rtde's ``DashboardClient``: this is the backend's independent way to stop
the program (``stop``) when the RTDE control link is stuck or gone, so it must never block the
process itself. Used for what only the dashboard can do: read the safety status, unlock a
protective stop (after the operator confirmed), close the safety popup, stop the program.
"""

from __future__ import annotations

import socket
import threading

from .errors import ControllerTimeout, DriverError

DASHBOARD_PORT = 29999


class DashboardConnection:
    def __init__(self, host: str, port: int = DASHBOARD_PORT, timeout_s: float = 2.0) -> None:
        self.host, self.port, self.timeout_s = host, port, timeout_s
        self._sock: socket.socket | None = None
        self._buffer = b""
        self._lock = threading.Lock()
        self.greeting = ""

    @property
    def is_connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> None:
        if self._sock is not None:
            return
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except socket.timeout:
            raise ControllerTimeout(f"{self.host}:{self.port}: the dashboard server did not accept within "
                                    f"{self.timeout_s:g} s") from None
        except OSError as exc:
            raise DriverError(f"{self.host}:{self.port}: cannot reach the dashboard server ({exc.strerror or exc})") from None
        self._sock, self._buffer = sock, b""
        try:
            self.greeting = self._read_line(sock, "the greeting")
        except DriverError:
            self.close()
            raise

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.close()
            except OSError:
                pass

    def _connected_socket(self) -> socket.socket:
        """The open connection, connecting first when there is none."""
        if self._sock is None:
            self.connect()
        if self._sock is None:  # connect() either opens it or raises
            raise DriverError(f"{self.host}:{self.port}: the dashboard connection did not open")
        return self._sock

    def command(self, text: str) -> str:
        """Send one command, return the controller's one-line answer (ControllerTimeout past the limit)."""
        with self._lock:
            sock = self._connected_socket()
            try:
                sock.sendall(text.encode() + b"\n")
            except OSError as exc:
                self.close()
                raise DriverError(f"{self.host}:{self.port}: dashboard connection lost sending {text!r} ({exc})") from None
            return self._read_line(sock, repr(text))

    def _read_line(self, sock: socket.socket, what: str) -> str:
        while b"\n" not in self._buffer:
            try:
                chunk = sock.recv(4096)
            except socket.timeout:
                self.close()
                raise ControllerTimeout(f"{self.host}:{self.port}: no dashboard answer to {what} within "
                                        f"{self.timeout_s:g} s") from None
            except OSError as exc:
                self.close()
                raise DriverError(f"{self.host}:{self.port}: dashboard connection lost waiting for {what} ({exc})") from None
            if not chunk:
                self.close()
                raise DriverError(f"{self.host}:{self.port}: the dashboard server closed the connection during {what}")
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return line.decode(errors="replace").strip()

    # -- the commands the backend uses ---------------------------------------------------------
    def polyscope_version(self) -> str:
        return self.command("PolyscopeVersion")

    def robot_mode(self) -> str:
        return self.command("robotmode").removeprefix("Robotmode:").strip()

    def safety_status(self) -> str:
        return self.command("safetystatus").removeprefix("Safetystatus:").strip()

    def stop_program(self) -> str:
        return self.command("stop")

    def unlock_protective_stop(self) -> str:
        """Only after the operator confirmed; the controller refuses within 5 s of the stop."""
        return self.command("unlock protective stop")

    def close_safety_popup(self) -> str:
        return self.command("close safety popup")
