"""Whether objects are at their targets, decided on their continuous poses.

A grid pose equal to the target is not enough: perception rounds a pose to the cell, and an object
half a cell beside its target (2.3 mm, turned 3.5 deg) rounds onto it (issue 14). An object is at
its target when its continuous pose (:class:`~npmo.calibration.continuous_pose.ContinuousPose`,
the grid frame) lies within ``perception.target_tolerance_mm`` of the target's body centre and
within ``perception.target_tolerance_deg`` of its yaw, modulo the shape's symmetry (for a small
body, within the turn that moves none of its points more than half the position tolerance, if that
is more, up to half a rotation bin where the next bin covers other cells:
``TargetError.yaw_tolerance``). An estimate
without a continuous pose, or whose one-sigma uncertainty is larger than the tolerance, cannot
confirm that: it is *not confirmed*, and DONE is never declared on it. A perceived pose's
uncertainty is taken as at least :class:`SigmaFloor` (perception's systematic error, which its
fit's sigma leaves out: a 10-object scene ended DONE, its worst body perceived 1.8 mm off, while
ground truth had one beyond the tolerance).

The same check serves the cycle (on perception's estimates) and the simulation's ground truth (on
MuJoCo's poses, :mod:`npmo.runtime.sim_session`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from npmo.calibration.continuous_pose import (BIN_DEG, ContinuousPose, body_radius_m, of_grid_pose, pose_error, rounded,
                                              signed_turn_deg)
from npmo.policies.footprint import ROTATION_BINS, footprint_cells
from npmo.policies.problem import Problem

from .config import PerceptionSettings

Pose = tuple[int, int, int]
MARGIN_SIGMAS = 2.0  # an estimate counts as within the tolerance when it is, this many sigmas nearer
SMALL_TURN_SHARE = 0.5  # of the position tolerance: how far a turn within the yaw tolerance may move a small body's points


@dataclass(frozen=True)
class Tolerance:
    position_m: float
    yaw_deg: float

    @classmethod
    def of(cls, settings: PerceptionSettings) -> "Tolerance":
        return cls(settings.target_tolerance_mm * 1e-3, settings.target_tolerance_deg)

    def text(self) -> str:
        return f"tolerance {self.position_m * 1e3:g} mm, {self.yaw_deg:g} deg"

    def to_json(self) -> dict[str, float]:
        return {"position_mm": self.position_m * 1e3, "yaw_deg": self.yaw_deg}


@dataclass(frozen=True)
class TargetError:
    """How far one object is from its target; ``position_m`` None where there is no continuous pose."""

    index: int
    name: str
    on_target_cell: bool  # its pose covers the target's cells (its continuous pose rounded, where known)
    position_m: float | None  # body centre to the target's (None: no continuous pose)
    yaw_deg: float | None  # modulo the shape's symmetry
    sigma_xy_m: float = 0.0  # the estimate's one-sigma uncertainty (0 for ground truth)
    sigma_yaw_deg: float = 0.0
    radius_m: float = 0.0  # the body's bounding circle (0: unknown; the yaw tolerance is then the configured one)
    # the layout's grid pose is the target's (the planner is done with it), whatever the continuous
    # pose rounds to; ``on_target_cell`` is where the continuous pose rounds, when there is one
    grid_at_target: bool | None = None
    # its footprint changes a rotation bin either side of the target's (a 1 x 2 tile's does, a
    # cube's does not): its yaw tolerance then stops at half a bin
    bin_matters: bool = True

    def yaw_tolerance(self, tolerance: Tolerance) -> float:
        """The configured yaw tolerance, or, for a small body, the turn that moves none of its points
        more than half the position tolerance (a 4.5 mm cube turned 18 deg moves its corners 1 mm):
        turns below that are not worth a push, and a camera cannot measure them on so small a top.
        Never more than half a rotation bin where the next bin covers other cells: a body turned
        further rounds onto it, off its target's cells (with the estimate's margin, the cycle and
        ground truth then agree)."""
        if self.radius_m <= 0:
            return tolerance.yaw_deg
        small = small_turn_deg(self.radius_m, tolerance)
        return max(tolerance.yaw_deg, min(small, BIN_DEG / 2) if self.bin_matters else small)

    @property
    def at_target_in_grid(self) -> bool:
        return self.on_target_cell if self.grid_at_target is None else self.grid_at_target

    @property
    def known(self) -> bool:
        return self.position_m is not None and self.yaw_deg is not None

    def confirmed(self, tolerance: Tolerance) -> bool:
        """A continuous pose certain enough to decide on: its uncertainty within the tolerance."""
        return (self.known and self.sigma_xy_m <= tolerance.position_m
                and self.sigma_yaw_deg <= self.yaw_tolerance(tolerance))

    def within(self, tolerance: Tolerance) -> bool:
        """At its target: confirmed, on the target's cell, and within both tolerances by a margin of
        ``MARGIN_SIGMAS`` of its uncertainty (an estimate 1.8 mm off, uncertain by 0.2 mm, is not
        within 2 mm: MuJoCo had such a body 2.1 mm off). Ground truth has no uncertainty."""
        return (self.confirmed(tolerance) and self.on_target_cell and self.position_m is not None
                and self.yaw_deg is not None
                and self.position_m + MARGIN_SIGMAS * self.sigma_xy_m <= tolerance.position_m
                and self.yaw_deg + MARGIN_SIGMAS * self.sigma_yaw_deg <= self.yaw_tolerance(tolerance))

    def estimate_within(self, tolerance: Tolerance) -> bool:
        """Confirmed, on the target's cell, and its estimate within both tolerances, without
        ``within``'s margin: where the body most likely is (the planner's layout), not DONE."""
        return (self.confirmed(tolerance) and self.on_target_cell and self.position_m is not None
                and self.yaw_deg is not None and self.position_m <= tolerance.position_m
                and self.yaw_deg <= self.yaw_tolerance(tolerance))

    def off_by(self) -> str:
        """``2.1 mm and 4.0 deg``, or ``by an unknown amount``."""
        if self.position_m is None or self.yaw_deg is None:
            return "by an unknown amount"
        return f"{self.position_m * 1e3:.1f} mm and {self.yaw_deg:.1f} deg"

    def why_not(self, tolerance: Tolerance) -> str:
        """Why this object does not count as at its target (empty when it does)."""
        if self.within(tolerance):
            return ""
        if not self.known:
            return f"{self.name} is not confirmed: perception gave no sub-cell pose, only its cell"
        if not self.confirmed(tolerance):
            return (f"{self.name} is not confirmed: its pose is uncertain by {self.sigma_xy_m * 1e3:.1f} mm and "
                    f"{self.sigma_yaw_deg:.1f} deg ({tolerance.text()})")
        where = "off its target" if self.on_target_cell else "off its target (not on its target cell)"
        unsure = ""
        assert self.position_m is not None and self.yaw_deg is not None
        if (self.on_target_cell and self.position_m <= tolerance.position_m
                and self.yaw_deg <= self.yaw_tolerance(tolerance)):  # within, but not by its uncertainty's margin
            unsure = f", uncertain by {self.sigma_xy_m * 1e3:.1f} mm and {self.sigma_yaw_deg:.1f} deg"
        return f"{self.name} is {self.off_by()} {where}{unsure} ({tolerance.text()})"

    def to_json(self, tolerance: Tolerance) -> dict[str, Any]:
        return {"object": self.index, "name": self.name, "on_target_cell": self.on_target_cell,
                "position_error_mm": None if self.position_m is None else round(self.position_m * 1e3, 3),
                "yaw_error_deg": None if self.yaw_deg is None else round(self.yaw_deg, 3),
                "confirmed": self.confirmed(tolerance), "within_tolerance": self.within(tolerance)}


def target_error(problem: Problem, index: int, grid_pose: Sequence[int], continuous: ContinuousPose | None,
                 cell_size: float, target: Sequence[int] | None = None) -> TargetError:
    """Object ``index`` at ``grid_pose`` (and ``continuous``, where known) against ``target`` (by
    default its own target)."""
    target = problem.target[index] if target is None else target
    want = tuple(int(v) for v in target)
    on_cell = tuple(int(v) for v in grid_pose) == want
    name = problem.names[index]
    if continuous is None:
        return TargetError(index, name, on_cell, None, None)
    shape = problem.shapes[index]
    # on the target's cell where the body is: its continuous pose rounded (the layout may keep a
    # nudged object on its expected pose, and a small body's yaw tolerance passes half a bin), on
    # the target's cells at any turn that covers them (a symmetric body); ground truth rounds so too
    cells = sorted(footprint_cells(shape, *rounded(shape, continuous, cell_size)))
    target_cells = sorted(footprint_cells(shape, *want))
    rounds_on = cells == target_cells
    bin_matters = any(sorted(footprint_cells(shape, want[0], want[1], (want[2] + d) % ROTATION_BINS)) != target_cells
                      for d in (-1, 1))
    position, yaw = pose_error(shape, continuous, of_grid_pose(shape, (want[0], want[1], want[2]), cell_size))
    return TargetError(index, name, rounds_on, position, yaw, continuous.sigma_xy_m, continuous.sigma_yaw_deg,
                       body_radius_m(shape, cell_size), grid_at_target=on_cell, bin_matters=bin_matters)


def small_turn_deg(radius_m: float, tolerance: Tolerance) -> float:
    """The turn that moves no point of a body of bounding radius ``radius_m`` more than
    ``SMALL_TURN_SHARE`` of the position tolerance (18 deg for a 4.5 mm cube at 2 mm)."""
    return math.degrees(SMALL_TURN_SHARE * tolerance.position_m / radius_m)


@dataclass(frozen=True)
class TargetCheck:
    """Every object's distance from its target, and what that means for DONE."""

    errors: tuple[TargetError, ...]
    tolerance: Tolerance

    @property
    def done(self) -> bool:
        """Every object confirmed within the tolerance of its target."""
        return all(e.within(self.tolerance) for e in self.errors)

    @property
    def on_target_cells(self) -> bool:
        return all(e.on_target_cell for e in self.errors)

    def off_sub_cell(self) -> list[TargetError]:
        """Objects at their target's grid pose in the layout, confirmed, but off it beyond the
        tolerance: less than a cell off (what a corrective push would fix), their continuous pose
        perhaps rounding to the next cell or bin."""
        return [e for e in self.errors if e.at_target_in_grid and e.confirmed(self.tolerance)
                and not e.within(self.tolerance)]

    def unconfirmed(self) -> list[TargetError]:
        return [e for e in self.errors if not e.confirmed(self.tolerance)]

    def shortfall(self) -> str:
        """Why the check is not done: each object that is not at its target, one clause each."""
        return "; ".join(e.why_not(self.tolerance) for e in self.errors if not e.within(self.tolerance))

    def worst(self, on_target_cell_only: bool = True) -> str:
        """How far off the objects (on their target cells) are: ``worst 1.2 mm, 0.8 deg``, with the
        count of those without a sub-cell pose; empty when there are none."""
        rows = [e for e in self.errors if e.at_target_in_grid or not on_target_cell_only]
        known = [e for e in rows if e.position_m is not None and e.yaw_deg is not None]
        parts = []
        if known:
            parts.append(f"worst {max(e.position_m or 0.0 for e in known) * 1e3:.1f} mm, "
                         f"{max(e.yaw_deg or 0.0 for e in known):.1f} deg")
        if len(known) < len(rows):
            parts.append(f"{len(rows) - len(known)} without a sub-cell pose")
        return "; ".join(parts)

    def to_json(self) -> list[dict[str, Any]]:
        return [e.to_json(self.tolerance) for e in self.errors]


@dataclass(frozen=True)
class SigmaFloor:
    """The least one-sigma uncertainty a perceived pose is taken to have: a fit's own sigma (its
    score's curvature) leaves out perception's systematic error (``perception.pose_sigma_floor_mm``,
    ``_deg``, measured by the hard perception bench)."""

    position_m: float = 0.0
    yaw_deg: float = 0.0

    @classmethod
    def of(cls, settings: PerceptionSettings) -> "SigmaFloor":
        return cls(settings.pose_sigma_floor_mm * 1e-3, settings.pose_sigma_floor_deg)

    def yaw_floor_deg(self, radius_m: float = 0.0) -> float:
        """The yaw floor of a body of bounding radius ``radius_m``: the configured one and the
        position floor seen at the body's far end, in quadrature (an outline misplaced by 0.3 mm
        turns a 1 x 2 tile's fit by 3.4 deg, a 60 mm bar's by 0.3 deg: a 1 x 2 tile read 2.5 deg
        off its target lay 9.1 deg off, a wrong DONE; MuJoCo, 20 objects, seed 6). 0: the
        configured floor alone."""
        if radius_m <= 0:
            return self.yaw_deg
        return math.hypot(self.yaw_deg, math.degrees(self.position_m / radius_m))

    def applied(self, pose: ContinuousPose | None, radius_m: float = 0.0) -> ContinuousPose | None:
        """``pose`` (of a body of bounding radius ``radius_m``) with its sigmas combined with the
        floor (in quadrature: independent errors)."""
        if pose is None:
            return None
        return replace(pose, sigma_xy_m=math.hypot(pose.sigma_xy_m, self.position_m),
                       sigma_yaw_deg=math.hypot(pose.sigma_yaw_deg, self.yaw_floor_deg(radius_m)))


def check_targets(problem: Problem, layout: Sequence[Sequence[int]], continuous: Sequence[ContinuousPose | None],
                  cell_size: float, tolerance: Tolerance, floor: SigmaFloor = SigmaFloor()) -> TargetCheck:
    """Each object of ``layout`` (grid poses) with its continuous pose (perceived: its uncertainty
    at least ``floor``, its yaw's at the floor of its size) against its own target."""
    errors = tuple(target_error(problem, i, layout[i], floor.applied(continuous[i], body_radius_m(problem.shapes[i], cell_size)),
                                cell_size) for i in range(problem.num_objects))
    return TargetCheck(errors, tolerance)


def nearest_turn(goal: ContinuousPose, start: ContinuousPose, symmetry: float) -> ContinuousPose:
    """``goal`` with its yaw taken, among those its symmetry makes the same (every ``symmetry``
    degrees), nearest ``start``'s: a corrective push turns by the least."""
    steps = round((start.yaw_deg - goal.yaw_deg) / symmetry)
    return replace(goal, yaw_deg=(goal.yaw_deg + steps * symmetry) % 360.0)


@dataclass(frozen=True)
class Correction:
    """A corrective push: object ``obj`` from its continuous pose ``start`` to ``goal`` (grid frame).
    ``verify``: the layout VERIFY holds it to (None: the next look is taken as it is);
    ``of_last_push``: it finishes the planner's last push (which stopped short), not a push of its own."""

    obj: int
    name: str
    start: ContinuousPose
    goal: ContinuousPose
    verify: Any = None  # (N, 3) grid poses
    of_last_push: bool = False

    def offset_mm(self) -> float:
        return 1000.0 * math.hypot(self.goal.x_m - self.start.x_m, self.goal.y_m - self.start.y_m)

    def turn_deg(self) -> float:
        return signed_turn_deg(self.start.yaw_deg, self.goal.yaw_deg)
