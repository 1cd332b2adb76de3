"""Kinematic TCP motion: straight lines with trapezoidal speed profiles, and decelerations.

A ``LinearSegment`` runs a TCP pose from ``start`` to ``end`` along a straight line (axis-angle
orientation interpolated on the geodesic), its path parameter following a trapezoid (or
triangle) profile with ``speed`` and ``acceleration``. The parameter is the translation length;
a pure rotation uses the angle (``speed`` then in rad/s). Blends are not modelled: a path passes
through every waypoint at rest. ``Deceleration`` continues the current segment from the current
speed, slowing at a given rate (stopl / a protective stop).
"""

from __future__ import annotations

import math

import numpy as np

from .kinematics import matrix_to_rotvec, rotvec_to_matrix


class Trapezoid:
    def __init__(self, length: float, speed: float, acceleration: float) -> None:
        self.length = max(0.0, float(length))
        v = max(1e-6, abs(float(speed)))
        a = max(1e-6, abs(float(acceleration)))
        t_acc = v / a
        d_acc = 0.5 * a * t_acc**2
        if 2 * d_acc >= self.length:  # triangle
            t_acc = math.sqrt(self.length / a) if self.length > 0 else 0.0
            v = a * t_acc
            d_acc = 0.5 * self.length
            t_cruise = 0.0
        else:
            t_cruise = (self.length - 2 * d_acc) / v
        self.v, self.a, self.t_acc, self.d_acc, self.t_cruise = v, a, t_acc, d_acc, t_cruise
        self.duration = 2 * t_acc + t_cruise

    def at(self, t: float) -> tuple[float, float]:
        """(s, ds/dt) at time t."""
        if t <= 0:
            return 0.0, 0.0
        if t >= self.duration:
            return self.length, 0.0
        if t < self.t_acc:
            return 0.5 * self.a * t * t, self.a * t
        if t < self.t_acc + self.t_cruise:
            return self.d_acc + self.v * (t - self.t_acc), self.v
        td = self.duration - t
        return self.length - 0.5 * self.a * td * td, self.a * td


class LinearSegment:
    """One movel: ``start`` -> ``end`` (UR pose vectors)."""

    def __init__(self, start, end, speed: float, acceleration: float, progress: int | None = None) -> None:
        self.start = np.asarray(start, dtype=float).copy()
        self.end = np.asarray(end, dtype=float).copy()
        self.progress = progress
        self._p0, self._dp = self.start[:3], self.end[:3] - self.start[:3]
        self._R0 = rotvec_to_matrix(self.start[3:])
        self._w = matrix_to_rotvec(self._R0.T @ rotvec_to_matrix(self.end[3:]))  # in the start frame
        dist = float(np.linalg.norm(self._dp))
        angle = float(np.linalg.norm(self._w))
        self._rotation_only = dist < 1e-6
        self.length = angle if self._rotation_only else dist
        self.profile = Trapezoid(self.length, speed, acceleration)
        self.speed, self.acceleration = float(speed), float(acceleration)

    def pose_at_s(self, s: float) -> np.ndarray:
        f = 1.0 if self.length <= 1e-12 else min(1.0, max(0.0, s / self.length))
        if f >= 1.0:
            return self.end.copy()
        p = self._p0 + f * self._dp
        R = self._R0 @ rotvec_to_matrix(f * self._w)
        return np.concatenate([p, matrix_to_rotvec(R)])

    def velocity_at(self, s: float, sdot: float) -> np.ndarray:
        if self.length <= 1e-12:
            return np.zeros(6)
        k = sdot / self.length
        return np.concatenate([self._dp * k, self._R0 @ self._w * k])


class Motion:
    """A queue of segments run one after the other; ``stop(decel)`` turns it into a deceleration."""

    def __init__(self, segments: list[LinearSegment], t0: float) -> None:
        self.segments = list(segments)
        self.index = 0
        self.t_start = t0
        self.decel: tuple[float, float, float, float] | None = None  # (t0, s0, v0, rate)
        self.done = not self.segments
        self.last_pose: np.ndarray | None = None
        self.last_speed = np.zeros(6)
        self.last_s = 0.0
        self.last_sdot = 0.0
        self.total_length = sum(s.length for s in self.segments)
        self.length_done = 0.0  # finished segments

    @property
    def current(self) -> LinearSegment | None:
        return self.segments[self.index] if self.index < len(self.segments) else None

    def stop(self, t: float, rate: float) -> None:
        """Decelerate from the current speed at ``rate`` (m/s^2, rad/s^2 on a rotation)."""
        if self.done or self.decel is not None:
            if self.decel is not None and not self.done:
                t0, s0, v0, _ = self.decel
                s, v = self._decel_at(t)
                self.decel = (t, s, v, max(1e-6, abs(rate)))
            return
        seg = self.current
        s, v = seg.profile.at(t - self.t_start)
        self.decel = (t, s, v, max(1e-6, abs(rate)))

    def _decel_at(self, t: float) -> tuple[float, float]:
        t0, s0, v0, d = self.decel
        dt = min(max(0.0, t - t0), v0 / d)
        return s0 + v0 * dt - 0.5 * d * dt * dt, v0 - d * dt

    def step(self, t: float) -> list[int]:
        """Advance to time t; returns the progress indices of segments started by this step."""
        started: list[int] = []
        while not self.done:
            seg = self.current
            if self.decel is not None:
                s, v = self._decel_at(t)
                if s >= seg.length:
                    s, v = seg.length, 0.0
                if v <= 1e-12:
                    self.done = True
                self._set(seg, s, max(v, 0.0))
                break
            s, v = seg.profile.at(t - self.t_start)
            if t - self.t_start < seg.profile.duration:
                self._set(seg, s, v)
                break
            self._set(seg, seg.length, 0.0)
            self.length_done += seg.length
            self.t_start += seg.profile.duration
            self.index += 1
            if self.index >= len(self.segments):
                self.done = True
            elif self.segments[self.index].progress is not None:
                started.append(self.segments[self.index].progress)
        return started

    def _set(self, seg: LinearSegment, s: float, v: float) -> None:
        self.last_pose = seg.pose_at_s(s)
        self.last_speed = seg.velocity_at(s, v)
        self.last_s, self.last_sdot = s, v

    def fraction(self) -> float:
        """How much of the whole path is behind (0..1)."""
        if self.total_length <= 0:
            return 1.0
        return min(1.0, (self.length_done + self.last_s) / self.total_length)
