"""Time-parameterised Cartesian paths: what a controller does with a list of waypoints.

Waypoints with blend 0 are stops; a run of waypoints joined by blends > 0 is driven as one
polyline at its speed (corners are passed, not rounded). Each stop-to-stop run has a trapezoidal
profile over its length under its speed and acceleration; rotation (about any axis) is
interpolated by slerp and paced so that it also keeps under ``max_angular_speed``. Sampled at
the controller rate this gives the commanded TCP pose per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npmo.drivers.types import Waypoint


def rotation_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    quaternion = np.array(q)
    return quaternion / np.linalg.norm(quaternion)


def quat_to_rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = math.acos(dot)
    return (math.sin((1 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)


def rotation_angle(q0: np.ndarray, q1: np.ndarray) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q0, q1)))))


def _trapezoid(length: float, v: float, a: float) -> tuple[float, float, float]:
    """(total time, cruise speed, time to reach it) for a rest-to-rest move of ``length``."""
    if length <= 0:
        return 0.0, v, 0.0
    t_acc = v / a
    if a * t_acc * t_acc >= length:  # triangular: never reaches v
        t_acc = math.sqrt(length / a)
        return 2 * t_acc, a * t_acc, t_acc
    return 2 * t_acc + (length - a * t_acc * t_acc) / v, v, t_acc


def _progress(t: float, total: float, v: float, t_acc: float, a: float, length: float) -> float:
    """Distance covered at time t along a trapezoid profile."""
    if t <= 0:
        return 0.0
    if t >= total:
        return length
    if t < t_acc:
        return 0.5 * a * t * t
    if t > total - t_acc:
        dt = total - t
        return length - 0.5 * a * dt * dt
    return 0.5 * a * t_acc * t_acc + v * (t - t_acc)


@dataclass
class _Run:
    positions: np.ndarray  # (K + 1, 3) polyline vertices, the run's start first
    quats: np.ndarray  # (K + 1, 4)
    seg_lengths: np.ndarray  # (K,) "effective" lengths: translation, or rotation scaled to a length
    total: float
    v: float
    t_acc: float
    a: float
    length: float
    last_waypoint: int  # index of the waypoint that ends this run


class CartesianTrajectory:
    """Commanded TCP pose as a function of time for a waypoint list from a start pose."""

    def __init__(self, start: np.ndarray, waypoints: list[Waypoint], max_angular_speed: float = 0.8):
        self.runs: list[_Run] = []
        pos = [np.asarray(start, dtype=float)[:3, 3]]
        quats = [rotation_to_quat(np.asarray(start, dtype=float)[:3, :3])]
        lengths: list[float] = []
        speed = accel = None
        for k, wp in enumerate(waypoints):
            t = np.asarray(wp.T_base_tcp, dtype=float)
            p, q = t[:3, 3], rotation_to_quat(t[:3, :3])
            speed = wp.speed if speed is None else min(speed, wp.speed)
            accel = wp.acceleration if accel is None else min(accel, wp.acceleration)
            # rotation paced by max_angular_speed, expressed as the equivalent length at `speed`
            rot_len = rotation_angle(quats[-1], q) / max_angular_speed * wp.speed
            lengths.append(max(float(np.linalg.norm(p - pos[-1])), rot_len))
            pos.append(p)
            quats.append(q)
            if wp.blend <= 0 or k == len(waypoints) - 1:
                seg = np.array(lengths)
                total_len = float(seg.sum())
                total, v, t_acc = _trapezoid(total_len, speed, accel)
                self.runs.append(_Run(np.array(pos), np.array(quats), seg, total, v, t_acc, accel, total_len, k))
                pos, quats, lengths = [p], [q], []
                speed = accel = None
        self.starts = np.cumsum([0.0] + [r.total for r in self.runs])
        self.duration = float(self.starts[-1])

    def sample(self, t: float) -> tuple[np.ndarray, int]:
        """(commanded T_base_tcp, waypoints completed) at time t."""
        k = int(np.searchsorted(self.starts, t, side="right") - 1)
        if k >= len(self.runs):
            k = len(self.runs) - 1
            t_local = self.runs[k].total
        else:
            t_local = t - self.starts[k]
        run = self.runs[k]
        s = _progress(t_local, run.total, run.v, run.t_acc, run.a, run.length)
        cum = np.concatenate([[0.0], np.cumsum(run.seg_lengths)])
        j = min(len(run.seg_lengths) - 1, max(0, int(np.searchsorted(cum, s, side="right")) - 1))
        seg = run.seg_lengths[j]
        u = 1.0 if seg <= 0 else min(1.0, (s - cum[j]) / seg)
        p = run.positions[j] + u * (run.positions[j + 1] - run.positions[j])
        q = slerp(run.quats[j], run.quats[j + 1], u)
        out = np.eye(4)
        out[:3, :3] = quat_to_rotation(q)
        out[:3, 3] = p
        done_before = 0 if k == 0 else self.runs[k - 1].last_waypoint + 1
        first_wp = done_before
        done = first_wp + int(np.searchsorted(cum[1:], s - 1e-12, side="right"))
        if t_local >= run.total:
            done = run.last_waypoint + 1
        return out, done
