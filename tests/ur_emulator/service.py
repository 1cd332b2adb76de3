"""A TCP listener on one loopback port with the fault switches every emulated server shares.

``silent``: connections are accepted and held, nothing is read or answered.
``drop(refuse_s)``: every open connection is closed; with ``refuse_s`` the listener itself is
closed for that long (connects are refused), then listens again.
"""

from __future__ import annotations

import socket
import threading
import time

from .hosts import check_loopback


class Service:
    name = "service"

    def __init__(self, ctl, host: str, port: int) -> None:
        check_loopback(host)
        self.ctl = ctl
        self.host, self.port = host, port
        self.silent = False
        self._listener: socket.socket | None = None
        self._conns: dict[int, socket.socket] = {}
        self._held: list[socket.socket] = []
        self._next_id = 0
        self._lock = threading.Lock()
        self._closed = False
        self._refuse_until = 0.0

    def bind(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, self.port))
        s.listen(8)
        s.settimeout(0.2)
        self._listener = s

    def start(self) -> None:
        threading.Thread(target=self._accept_loop, name=f"{self.name}-accept", daemon=True).start()

    def _accept_loop(self) -> None:
        while not self._closed:
            if self._listener is None:
                if time.monotonic() >= self._refuse_until:
                    try:
                        self.bind()
                        self.ctl.log(f"{self.name}_listening", again=True)
                    except OSError:
                        time.sleep(0.05)
                        continue
                else:
                    time.sleep(0.02)
                    continue
            try:
                conn, addr = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                if self._closed:
                    return
                time.sleep(0.02)
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                cid = self._next_id
                self._next_id += 1
            self.ctl.log(f"{self.name}_connect", conn=cid, peer=f"{addr[0]}:{addr[1]}", silent=self.silent)
            if self.silent:
                with self._lock:
                    self._held.append(conn)
                continue
            with self._lock:
                self._conns[cid] = conn
            threading.Thread(target=self._run, args=(cid, conn), name=f"{self.name}-{cid}", daemon=True).start()

    def _run(self, cid: int, conn: socket.socket) -> None:
        try:
            self.serve(cid, conn)
        except OSError:
            pass
        except Exception as exc:  # a protocol error: log it, drop the connection
            self.ctl.log(f"{self.name}_error", conn=cid, error=f"{type(exc).__name__}: {exc}")
        finally:
            with self._lock:
                self._conns.pop(cid, None)
            try:
                conn.close()
            except OSError:
                pass
            self.on_closed(cid)
            self.ctl.log(f"{self.name}_disconnect", conn=cid)

    def serve(self, cid: int, conn: socket.socket) -> None:  # overridden
        raise NotImplementedError

    def on_closed(self, cid: int) -> None:
        pass

    def drop(self, refuse_s: float = 0.0) -> int:
        """Close every connection (and refuse new ones for ``refuse_s``); returns how many."""
        with self._lock:
            conns = list(self._conns.values()) + self._held
            self._held = []
        if refuse_s > 0:
            self._refuse_until = time.monotonic() + refuse_s
            lst, self._listener = self._listener, None
            if lst is not None:
                lst.close()
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            try:
                c.close()
            except OSError:
                pass
        return len(conns)

    def close(self) -> None:
        self._closed = True
        self.drop()
        if self._listener is not None:
            self._listener.close()


def recv_some(conn: socket.socket, n: int = 65536) -> bytes:
    data = conn.recv(n)
    if not data:
        raise ConnectionResetError("peer closed")
    return data
