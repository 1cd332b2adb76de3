"""Faults injected into the simulated workcell at its narrowest seams: the camera, the arm, the planner.

What a real workcell does now and then, on purpose and reproducibly, so that each is seen to end
safely (the arm stopped first, the session recorded) and the loop to recover where it can (look
again, replan, retry the push) without ever reporting a wrong success (``npmo bench faults``).
A fault is named by its kind and when it strikes (``at``: the n-th camera read, arm move or
planner decision of the session, 1-based), for ``count`` of them in a row; ``sim.faults`` in the
runtime config, or the bench, lists them.

- ``camera_drop``: the read raises a driver error (no frame within the timeout: a USB dropout);
- ``camera_freeze``: the read returns the frame before again, timestamp and all (a stalled stream);
- ``camera_nan``: a 40 x 40 patch of the depth is NaN (a driver or a conversion gone wrong);
- ``camera_wrong_size``: the depth comes 16 rows short of the intrinsics (a mis-set stream);
- ``arm_fault``: the move stops halfway along its waypoints with a controller fault;
- ``object_slip``: halfway along the move, the body under the pad slips 1.5 cells sideways out
  from under it (a part whose grip let go), and the move goes on;
- ``planner_raise``: the planner raises instead of answering;
- ``planner_overrun``: the planner answers only after ``OVERRUN_S`` (three times a 1 s budget).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import Literal

import numpy as np

from npmo.drivers.errors import DriverError
from npmo.drivers.interfaces import Arm, DepthCamera
from npmo.drivers.types import ArmState, CameraIntrinsics, DepthFrame, MoveOutcome, MoveResult, Waypoint

FaultKind = Literal["camera_drop", "camera_freeze", "camera_nan", "camera_wrong_size", "arm_fault", "object_slip",
                    "planner_raise", "planner_overrun"]
FAULT_KINDS: tuple[str, ...] = FaultKind.__args__  # type: ignore[attr-defined]
CAMERA_FAULTS = ("camera_drop", "camera_freeze", "camera_nan", "camera_wrong_size")
ARM_FAULTS = ("arm_fault", "object_slip")
PLANNER_FAULTS = ("planner_raise", "planner_overrun")
NAN_PATCH_PX = 40
SHORT_ROWS = 16
SLIP_CELLS = 1.5
OVERRUN_S = 3.0


@dataclasses.dataclass(frozen=True)
class Fault:
    kind: str
    at: int = 1  # the n-th call of its seam (camera read, arm move, planner decision), 1-based
    count: int = 1  # calls in a row it strikes

    def strikes(self, call: int) -> bool:
        return self.at <= call < self.at + self.count

    def text(self) -> str:
        return f"{self.kind} at call {self.at}" + (f" (x{self.count})" if self.count > 1 else "")


class _Seam:
    """Counts one seam's calls and says which of its faults strikes the current one."""

    def __init__(self, faults: Sequence[Fault], kinds: Sequence[str]):
        self.faults = [f for f in faults if f.kind in kinds]
        self.calls = 0
        self.struck: list[str] = []  # kinds, in the order they struck

    def next(self) -> str | None:
        self.calls += 1
        for f in self.faults:
            if f.strikes(self.calls):
                self.struck.append(f.kind)
                return f.kind
        return None


class FaultyCamera(DepthCamera):
    """``inner`` with the camera faults of ``faults`` on its reads."""

    def __init__(self, inner: DepthCamera, faults: Sequence[Fault]):
        self.inner = inner
        self.seam = _Seam(faults, CAMERA_FAULTS)
        self._last: DepthFrame | None = None

    def connect(self) -> None:
        self.inner.connect()

    def close(self) -> None:
        self.inner.close()

    @property
    def is_connected(self) -> bool:
        return self.inner.is_connected

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.inner.intrinsics

    def read(self) -> DepthFrame:
        kind = self.seam.next()
        if kind == "camera_drop":
            raise DriverError("no depth frame within the timeout (injected: camera_drop)")
        if kind == "camera_freeze" and self._last is not None:
            return self._last
        frame = self.inner.read()
        self._last = frame
        if kind == "camera_nan":
            depth = frame.depth.copy()
            h, w = depth.shape
            depth[h // 2:h // 2 + NAN_PATCH_PX, w // 2:w // 2 + NAN_PATCH_PX] = np.nan
            return dataclasses.replace(frame, depth=depth)
        if kind == "camera_wrong_size":
            color = None if frame.color is None else frame.color[:-SHORT_ROWS]
            return dataclasses.replace(frame, depth=frame.depth[:-SHORT_ROWS].copy(), color=color)
        return frame


class FaultyArm(Arm):
    """``inner`` (a :class:`~npmo.sim_backend.sim_arm.SimArm`) with the arm faults of ``faults`` on
    its moves; ``cell``: the workcell an object slips in."""

    def __init__(self, inner: Arm, faults: Sequence[Fault], cell=None):
        self.inner = inner
        self.cell = cell
        self.seam = _Seam(faults, ARM_FAULTS)

    def connect(self) -> None:
        self.inner.connect()

    def close(self) -> None:
        self.inner.close()

    @property
    def is_connected(self) -> bool:
        return self.inner.is_connected

    def state(self) -> ArmState:
        return self.inner.state()

    def stop(self) -> None:
        self.inner.stop()

    def clear_fault(self) -> None:
        self.inner.clear_fault()

    def move_path(self, waypoints: list[Waypoint]) -> MoveResult:
        kind = self.seam.next() if _presses(waypoints) else None  # faults strike pushes, not moves through the air
        if kind is None or len(waypoints) < 2:
            return self.inner.move_path(waypoints)
        half = max(1, len(waypoints) // 2)
        first = self.inner.move_path(waypoints[:half])
        if not first.reached:
            return first
        if kind == "arm_fault":
            self.inner.stop()
            return MoveResult(MoveOutcome.FAULT, "controller fault mid-path (injected: arm_fault)", first.duration_s,
                              first.waypoints_done, self.inner.state())
        self._slip_under_pad()
        rest = self.inner.move_path(waypoints[half:])
        return dataclasses.replace(rest, duration_s=first.duration_s + rest.duration_s,
                                   waypoints_done=first.waypoints_done + rest.waypoints_done)

    def _slip_under_pad(self) -> None:
        """The body nearest the pad slides ``SLIP_CELLS`` sideways (across the pad's last motion) out
        from under it, to the side where it overlaps nothing; none when no side is free."""
        cell = self.cell
        if cell is None:
            return
        pad = self.inner.state().T_base_tcp[:3, 3]
        truth = cell.ground_truth().objects
        poses = [t.continuous for t in truth]
        grid_pad = np.linalg.inv(cell.workspace.T_base_grid) @ np.array([pad[0], pad[1], pad[2], 1.0])
        i = int(np.argmin([math.hypot(p.x_m - grid_pad[0], p.y_m - grid_pad[1]) for p in poses]))
        step = SLIP_CELLS * cell.workspace.cell_size
        for dx, dy in ((step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)):
            moved = list(poses)
            moved[i] = dataclasses.replace(poses[i], x_m=poses[i].x_m + dx, y_m=poses[i].y_m + dy)
            try:
                cell.place_objects(moved, settle_s=0.0)
                return
            except ValueError:  # would overlap a neighbour or a wall on that side
                continue


def _presses(waypoints: list[Waypoint]) -> bool:
    """A push: some waypoint presses (a force toward the table), as no move through the air does."""
    return any(wp.press_force is not None and wp.press_force > 0 for wp in waypoints)


class FaultyPlanner:
    """``inner`` with the planner faults of ``faults`` on its decisions (``act``)."""

    def __init__(self, inner, faults: Sequence[Fault]):
        self.inner = inner
        self.name = inner.name
        self.seam = _Seam(faults, PLANNER_FAULTS)

    def reset(self, world, seed: int | None = None) -> None:
        self.inner.reset(world, seed)

    def act(self, state):
        kind = self.seam.next()
        if kind == "planner_raise":
            raise RuntimeError("the planner raised (injected: planner_raise)")
        if kind == "planner_overrun":
            time.sleep(OVERRUN_S)
        return self.inner.act(state)

    def __getattr__(self, name: str):  # the planner's own attributes (its budget, its tree), as they are
        return getattr(self.inner, name)
