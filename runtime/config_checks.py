"""The runtime config's checks beyond one field: which backend takes which sections, and the
settings that must agree with the safety limits and with each other (checked again per path by
:func:`npmo.drivers.limits.check_waypoints`). Each check returns every problem it finds, one line
each, ``{file}: {dotted.key}: {what is wrong}``."""

from __future__ import annotations

import ipaddress
import math
import re
from typing import TYPE_CHECKING

import numpy as np

from npmo.schema import problem, shown

if TYPE_CHECKING:
    from .config import RuntimeConfig

# RTDE runs at 125 Hz on a CB3 and 500 Hz on an e-Series; unknown (null): assume the slower.
SLOWEST_RTDE_HZ = 125
MOTION_SPEEDS = ("travel_speed", "descend_speed", "slide_speed", "lift_speed")


def backend_problems(data: object, source: str) -> list[str]:
    """An unknown backend, a section of the other backend, a required key left out."""
    from .config import _REQUIRED, BACKEND_KEYS, BACKENDS

    if not isinstance(data, dict):
        return []  # the schema names the top level
    backend = data.get("backend", "sim")
    if not isinstance(backend, str) or backend not in BACKENDS:
        return [f"{source}: backend: unknown backend {shown(backend)} (known: {', '.join(BACKENDS)})"]
    problems = [f"{source}: {key}: only for backend {other} (this configuration's backend is {backend})"
                for other, keys in BACKEND_KEYS.items() if other != backend for key in keys if key in data]
    for key, what in _REQUIRED.get(backend, {}).items():
        section, _, name = key.rpartition(".")
        holder = data.get(section) if section else data
        if holder is not None and not isinstance(holder, dict):
            continue  # the schema names the section that is not a mapping
        if holder is None or holder.get(name) is None:
            problems.append(f"{source}: {key}: required for backend {backend} ({what})")
    return problems


def cross_check(config: RuntimeConfig, source: str) -> list[str]:
    """Every disagreement between the settings and the safety limits, and between settings."""
    m, s = config.motion, config.safety
    problems = [f"motion.{name}: {getattr(m, name):g} m/s is above safety.max_tcp_speed ({s.max_tcp_speed:g} m/s)"
                for name in MOTION_SPEEDS if getattr(m, name) > s.max_tcp_speed]
    if m.acceleration > s.max_tcp_acceleration:
        problems.append(f"motion.acceleration: {m.acceleration:g} m/s^2 is above "
                        f"safety.max_tcp_acceleration ({s.max_tcp_acceleration:g} m/s^2)")
    if m.slide_blend_m > s.max_blend:
        problems.append(f"motion.slide_blend_m: {m.slide_blend_m:g} m is above safety.max_blend ({s.max_blend:g} m)")
    if not s.inside_box(np.array(m.home_position_m)):
        problems.append(f"motion.home_position_m: {list(m.home_position_m)} is outside the safety workspace box "
                        f"{list(s.workspace_min)}..{list(s.workspace_max)}")
    if m.press_force_n is not None and m.press_force_n >= s.max_contact_force:
        problems.append(f"motion.press_force_n: {m.press_force_n:g} N is not below safety.max_contact_force "
                        f"({s.max_contact_force:g} N): every push would stop the arm")
    if config.backend == "ur3":
        problems.extend(_ur3_problems(config))
    from ..policies.planners import PLANNERS  # here, not at the top: it loads the compiled grid kernels

    if config.planner.name not in PLANNERS:
        problems.append(f"planner.name: unknown planner {shown(config.planner.name)} (known: {', '.join(sorted(PLANNERS))})")
    return [f"{source}: {p}" for p in problems]


def _ur3_problems(config: RuntimeConfig) -> list[str]:
    r, c, m, s, sc = config.robot, config.camera, config.motion, config.safety, config.scene
    assert r is not None and c is not None and sc is not None  # parse_config fills a ur3 config's sections
    problems = []
    if m.press_force_n is not None:
        problems.append(f"motion.press_force_n: {m.press_force_n:g} N needs the UR's force mode, which the ur-rtde "
                        "backend does not drive yet; leave it out or null (the pad then presses by position)")
    if r.stop_deceleration < m.acceleration:
        problems.append(f"robot.stop_deceleration: {r.stop_deceleration:g} m/s^2 is below motion.acceleration "
                        f"({m.acceleration:g} m/s^2): a stop would take longer than the planned ramp-down")
    if r.stop_deceleration > s.max_tcp_acceleration:
        problems.append(f"robot.stop_deceleration: {r.stop_deceleration:g} m/s^2 is above safety.max_tcp_acceleration "
                        f"({s.max_tcp_acceleration:g} m/s^2)")
    rate = r.rtde_frequency_hz or SLOWEST_RTDE_HZ
    if r.stale_state_s < 2.0 / rate:
        problems.append(f"robot.stale_state_s: {r.stale_state_s:g} s is under two RTDE periods at {rate} Hz "
                        f"({2.0 / rate:g} s): every state would look stale")
    if math.hypot(*r.tcp_offset_m) == 0.0:
        problems.append("robot.tcp_offset_m: the pad tip cannot be at the flange (expected the tool's offset, "
                        "e.g. [0, 0, 0.12])")
    if c.driver == "recorded" and c.recording is None:
        problems.append("camera.recording: required for driver recorded (the frames directory)")
    if c.driver != "recorded" and c.recording is not None:
        problems.append(f"camera.recording: only for driver recorded (this camera's driver is {c.driver})")
    if c.frame_timeout_s < 2.0 / c.fps:
        problems.append(f"camera.frame_timeout_s: {c.frame_timeout_s:g} s is under two frame periods at {c.fps} fps "
                        f"({2.0 / c.fps:g} s)")
    if sc.object_height_m + m.travel_height_m <= sc.wall_height_m:
        problems.append(f"scene.wall_height_m: {sc.wall_height_m:g} m walls are not below the travelling pad "
                        f"(scene.object_height_m + motion.travel_height_m = {sc.object_height_m + m.travel_height_m:g} m)")
    return problems


_HOST_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")


def check_host(host: str) -> str:
    """``host`` if it is an IPv4 dotted quad or a hostname (RFC 1123); the field's error otherwise."""
    reason = _host_problem(host)
    if reason:
        raise problem(f"{reason}, got {shown(host)}")
    return host


def _host_problem(host: str) -> str | None:
    if host != host.strip() or any(ch.isspace() for ch in host):
        return "expected an IPv4 address or a hostname without spaces"
    labels = host.rstrip(".").split(".") if host != "." else []
    if labels and all(label.isdigit() for label in labels):  # meant as an address
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return "expected an IPv4 address as four numbers 0-255 (a.b.c.d)"
        return None
    if ":" in host:
        return "expected an IPv4 address or a hostname (not IPv6)"
    if len(host) > 253 or not labels or not all(_HOST_LABEL.match(label) for label in labels):
        return "expected an IPv4 address or a hostname (letters, digits and '-' between dots)"
    return None
