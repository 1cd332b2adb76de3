"""RTDE server (port 30004): protocol negotiation, recipes, start/pause, data packages both ways.

Per connection: one thread reads requests and incoming data packages, one sender thread
streams the output recipes at their frequencies while started. ``stall`` stops the data
packages (the socket stays open and requests are still answered).
"""

from __future__ import annotations

import socket
import struct
import threading
import time

from . import rtde_protocol as rp
from .service import Service, recv_some


class _Output:
    def __init__(self, rid: int, names: list[str], types: list[str], frequency: float) -> None:
        self.id, self.names, self.types, self.frequency = rid, names, types, frequency
        self.struct = rp.recipe_struct(types)
        self.next_t = 0.0


class _Input:
    def __init__(self, rid: int, names: list[str], types: list[str]) -> None:
        self.id, self.names, self.types = rid, names, types
        self.struct = rp.recipe_struct(types)


_ZERO = {"BOOL": False, "UINT8": 0, "UINT32": 0, "UINT64": 0, "INT32": 0, "DOUBLE": 0.0,
         "VECTOR3D": [0.0] * 3, "VECTOR6D": [0.0] * 6, "VECTOR6INT32": [0] * 6, "VECTOR6UINT32": [0] * 6}


class RTDEServer(Service):
    name = "rtde"
    port_default = 30004

    def __init__(self, ctl, host: str, port: int = 30004, max_protocol_version: int = 2,
                 in_use: tuple[str, ...] = ()) -> None:
        super().__init__(ctl, host, port)
        self.max_protocol_version = int(max_protocol_version)
        self.stalled = False
        self._claims: dict[str, int] = {name: -1 for name in in_use}  # input name -> connection (-1: fieldbus)

    # ---- connection
    def serve(self, cid: int, conn: socket.socket) -> None:
        reader = rp.PackageReader()
        st = {"version": 1, "outputs": [], "inputs": {}, "started": False, "next_in": 1, "next_out": 1,
              "send_lock": threading.Lock(), "alive": True, "data_in": 0}
        sender = threading.Thread(target=self._sender, args=(cid, conn, st), name=f"rtde-send-{cid}", daemon=True)
        sender.start()
        try:
            while True:
                for ptype, payload in reader.feed(recv_some(conn)):
                    self._handle(cid, conn, st, ptype, payload)
        finally:
            st["alive"] = False

    def on_closed(self, cid: int) -> None:
        with self.ctl.lock:
            for k in [k for k, v in self._claims.items() if v == cid]:
                del self._claims[k]

    def _reply(self, conn, st, ptype: int, payload: bytes) -> None:
        with st["send_lock"]:
            conn.sendall(rp.pack(ptype, payload))

    def _handle(self, cid, conn, st, ptype: int, payload: bytes) -> None:
        ctl = self.ctl
        if ptype == rp.DATA_PACKAGE:
            rid = payload[0]
            recipe = st["inputs"].get(rid)
            if recipe is None:
                ctl.log("rtde_data_unknown_recipe", conn=cid, recipe=rid)
                return
            values = recipe.struct.unpack_from(payload, 1)
            vals = _group(values, recipe.types)
            with ctl.lock:
                for name, v in zip(recipe.names, vals):
                    ctl.set_input(name, v)
            st["data_in"] += 1
            return
        name = rp.PACKAGE_NAMES.get(ptype, f"type_{ptype}")
        if ptype == rp.REQUEST_PROTOCOL_VERSION:
            (version,) = struct.unpack(">H", payload[:2])
            ok = 1 <= version <= self.max_protocol_version
            if ok:
                st["version"] = version
            ctl.log("rtde_protocol_version", conn=cid, requested=version, accepted=ok)
            self._reply(conn, st, ptype, bytes([1 if ok else 0]))
        elif ptype == rp.GET_URCONTROL_VERSION:
            v = (list(ctl.version) + [0, 0, 0, 0])[:4]
            ctl.log("rtde_get_urcontrol_version", conn=cid, version=v)
            self._reply(conn, st, ptype, struct.pack(">IIII", *v))
        elif ptype == rp.TEXT_MESSAGE:
            ctl.log("rtde_text_message", conn=cid, message=_text(payload, st["version"]))
        elif ptype == rp.CONTROL_PACKAGE_SETUP_OUTPUTS:
            if st["version"] >= 2:
                (freq,) = struct.unpack(">d", payload[:8])
                text = payload[8:].decode(errors="replace")
            else:
                freq, text = ctl.frequency, payload.decode(errors="replace")
            names = rp.split_names(text)
            types = [rp.output_type(n) or "NOT_FOUND" for n in names]
            ok = bool(names) and "NOT_FOUND" not in types and 0 < freq <= ctl.frequency
            rid = 0
            if ok:
                rid = st["next_out"]
                st["next_out"] += 1
                st["outputs"].append(_Output(rid, names, types, freq))
            ctl.log("rtde_output_recipe", conn=cid, id=rid, frequency=freq, names=names, types=types)
            self._reply(conn, st, ptype, bytes([rid]) + ",".join(types).encode())
        elif ptype == rp.CONTROL_PACKAGE_SETUP_INPUTS:
            names = rp.split_names(payload.decode(errors="replace"))
            types = []
            with ctl.lock:
                for n in names:
                    t = rp.input_type(n)
                    owner = self._claims.get(n)
                    if t is None:
                        types.append("NOT_FOUND")
                    elif owner is not None and owner != cid:
                        types.append("IN_USE")
                    else:
                        types.append(t)
                ok = bool(names) and not any(t in ("NOT_FOUND", "IN_USE") for t in types)
                rid = 0
                if ok:
                    for n in names:
                        self._claims[n] = cid
                    rid = st["next_in"]
                    st["next_in"] += 1
                    st["inputs"][rid] = _Input(rid, names, types)
            ctl.log("rtde_input_recipe", conn=cid, id=rid, names=names, types=types)
            self._reply(conn, st, ptype, bytes([rid]) + ",".join(types).encode())
        elif ptype == rp.CONTROL_PACKAGE_START:
            ok = bool(st["outputs"]) or bool(st["inputs"])
            for o in st["outputs"]:
                o.next_t = time.monotonic()
            ctl.log("rtde_start", conn=cid, accepted=ok)
            # The reply goes out before the first data package, as a real controller sends it: a client
            # (ur_rtde's sendStart) reads exactly one package for the reply, and a data package that
            # slipped in first (the sender thread seeing "started" early, on a loaded machine) left it
            # waiting for a start that never came ("Failed to start RTDE data synchronization").
            self._reply(conn, st, ptype, bytes([1 if ok else 0]))
            st["started"] = ok
        elif ptype == rp.CONTROL_PACKAGE_PAUSE:
            st["started"] = False
            ctl.log("rtde_pause", conn=cid)
            self._reply(conn, st, ptype, bytes([1]))
        else:
            ctl.log("rtde_unknown_package", conn=cid, type=ptype, name=name, size=len(payload))

    def _sender(self, cid, conn, st) -> None:
        ctl = self.ctl
        while st["alive"]:
            if not st["started"] or self.stalled or not st["outputs"]:
                time.sleep(0.002)
                continue
            now = time.monotonic()
            due = [o for o in st["outputs"] if o.next_t <= now]
            if due:
                packages = []
                with ctl.lock:
                    for o in due:
                        vals = []
                        for n, t in zip(o.names, o.types):
                            v = ctl.output_value(n)
                            vals.append(_ZERO[t] if v is None else v)
                        packages.append((o, vals))
                data = b"".join(rp.pack(rp.DATA_PACKAGE, bytes([o.id]) + o.struct.pack(*_flatten(vals, o.types)))
                                for o, vals in packages)
                try:
                    with st["send_lock"]:
                        conn.sendall(data)
                except OSError:
                    return
                for o in due:
                    o.next_t += 1.0 / o.frequency
                    if o.next_t < now - 0.05:  # far behind (a stall, a slow machine): do not burst
                        o.next_t = now + 1.0 / o.frequency
            nxt = min(o.next_t for o in st["outputs"])
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(min(delay, 0.01))


def _flatten(vals, types):
    out = []
    for v, t in zip(vals, types):
        if t.startswith("VECTOR"):
            out.extend(v)
        elif t == "BOOL":
            out.append(bool(v))
        elif t in ("UINT8", "UINT32", "UINT64", "INT32"):
            out.append(int(v))
        else:
            out.append(float(v))
    return out


def _group(values, types):
    out, i = [], 0
    for t in types:
        n = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}.get(t, 1)
        out.append(list(values[i:i + n]) if n > 1 else values[i])
        i += n
    return out


def _text(payload: bytes, version: int) -> str:
    try:
        if version >= 2:
            n = payload[0]
            msg = payload[1:1 + n].decode(errors="replace")
            k = payload[1 + n]
            src = payload[2 + n:2 + n + k].decode(errors="replace")
            return f"{src}: {msg}"
        return payload.decode(errors="replace")
    except IndexError:
        return payload.decode(errors="replace")
