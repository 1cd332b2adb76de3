"""Loopback addresses: every socket of the emulator stays inside 127.0.0.0/8.

Linux routes the whole 127/8 block to ``lo``, so each emulator gets its own address (the UR
ports 30004 / 29999 / 30003 are fixed) and several can run side by side.
"""

from __future__ import annotations

import ipaddress
import random
import socket

UR_PORTS = (30004, 29999, 30003)


def check_loopback(host: str) -> str:
    if ipaddress.ip_address(host) not in ipaddress.ip_network("127.0.0.0/8"):
        raise ValueError(f"the UR emulator only binds loopback addresses (127.0.0.0/8), not {host}")
    return host


def ports_free(host: str, ports=UR_PORTS) -> bool:
    socks = []
    try:
        for p in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            socks.append(s)
            s.bind((host, p))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def pick_loopback_host(rng: random.Random | None = None, tries: int = 50) -> str:
    """A random 127.x.y.z (not 127.0.0.x) whose UR ports are free right now."""
    rng = rng or random.Random()
    for _ in range(tries):
        host = f"127.{rng.randint(1, 254)}.{rng.randint(0, 255)}.{rng.randint(1, 254)}"
        if ports_free(host):
            return host
    raise RuntimeError("no free loopback address found for the UR emulator")
