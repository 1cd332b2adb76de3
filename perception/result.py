"""What perception hands the runtime: the planner's layout, per object a pose with confidence and
residual, and diagnostics for everything it could not explain (never dropped, never guessed)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose
from npmo.policies.problem import Pose, Problem

from .table_plane import TablePlane

Cell = tuple[int, int]


class DiagnosticKind(str, Enum):
    MISSING = "missing"  # an object of the scenario was not found (occluded, or off the workspace)
    OFF_WORKSPACE = "off_workspace"  # found, but its footprint leaves the grid
    UNEXPECTED_BLOB = "unexpected_blob"  # something above the table no object explains (a hand, a foreign object)
    MERGED = "merged"  # several objects in one segment (touching); resolved or not
    AMBIGUOUS_IDENTITY = "ambiguous_identity"  # objects of identical shape: either may be either
    LOW_CONFIDENCE = "low_confidence"  # a pose whose fit is poor or barely better than another
    INVALID_LAYOUT = "invalid_layout"  # the poses overlap each other or a wall
    TABLE_PLANE = "table_plane"  # the fitted table disagrees with the calibration, or was not found
    BAD_FRAME = "bad_frame"  # the frame cannot be perceived from (frame_checks): nothing was placed
    NOT_FLAT = "not_flat"  # an object shows its uncoloured core on top: turned over, or on its side


@dataclass(frozen=True)
class Diagnostic:
    kind: DiagnosticKind
    message: str
    objects: tuple[str, ...] = ()
    cells: tuple[Cell, ...] = ()  # grid cells concerned (may lie outside the grid, by up to the map's pad)
    blocking: bool = True  # the layout must not be planned on as it stands

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "message": self.message, "objects": list(self.objects),
                "cells": [list(c) for c in self.cells], "blocking": self.blocking}


@dataclass(frozen=True)
class ObjectEstimate:
    index: int
    name: str
    pose: Pose | None  # None: not found
    confidence: float  # 0..1: fit quality times how clearly the best pose beats the next one
    residual_m: float  # centre of the seen body minus centre of the model over the seen cells (metres)
    mismatch_m2: float  # area where model and observation disagree (square metres)
    equivalent_rotations: tuple[int, ...] = ()  # bins that look the same as pose's (symmetric bodies)
    interchangeable_with: tuple[str, ...] = ()  # objects of identical shape: the assignment may be swapped
    segment: int = -1  # the segment it was found in (-1: none)
    visible_fraction: float = 0.0  # of the body's area, how much was observed
    # the pose fitted to the evidence below the cell (None: not found, or no sub-cell fit); ``pose``
    # is the grid pose rounded from it where there is one
    continuous: ContinuousPose | None = None

    def to_json(self) -> dict[str, Any]:
        return {"index": self.index, "name": self.name, "pose": list(self.pose) if self.pose else None,
                "confidence": round(self.confidence, 4), "residual_m": round(self.residual_m, 6),
                "mismatch_m2": round(self.mismatch_m2, 8), "equivalent_rotations": list(self.equivalent_rotations),
                "interchangeable_with": list(self.interchangeable_with), "segment": self.segment,
                "visible_fraction": round(self.visible_fraction, 4),
                "continuous": self.continuous.to_json() if self.continuous else None}


@dataclass(frozen=True)
class PerceptionResult:
    objects: tuple[ObjectEstimate, ...]
    layout: Problem | None  # the target problem at the perceived poses; None unless every object is placed validly
    diagnostics: tuple[Diagnostic, ...]
    plane: TablePlane
    occupancy: np.ndarray  # (M, M) int8 like the planner's grid: 0 free, 1 wall, i + 2 object i
    height_map: np.ndarray  # (M, M) float32 mean height above the table of what is on a cell (nan: nothing seen)
    timings_ms: dict[str, float] = field(default_factory=dict)
    # grid-frame points (x, y, m) where a view from straight above would settle what this look left in
    # doubt (objects missing where expected, unsure, or blobs), most useful first
    look_at: tuple[tuple[float, float], ...] = ()
    views: int = 1  # frames fused into this result

    @property
    def ok(self) -> bool:
        """A complete, valid layout and nothing blocking."""
        return self.layout is not None and not any(d.blocking for d in self.diagnostics)

    @property
    def poses(self) -> tuple[Pose | None, ...]:
        return tuple(o.pose for o in self.objects)

    def of_kind(self, kind: DiagnosticKind) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.kind is kind]

    def summary(self) -> str:
        found = sum(o.pose is not None for o in self.objects)
        lines = [f"{found}/{len(self.objects)} objects placed; layout {'complete' if self.layout is not None else 'incomplete'}"]
        lines += [f"  {d.kind.value}{' (blocking)' if d.blocking else ''}: {d.message}" for d in self.diagnostics]
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        return {"ok": self.ok, "objects": [o.to_json() for o in self.objects],
                "diagnostics": [d.to_json() for d in self.diagnostics],
                "plane": {"normal": self.plane.normal.tolist(), "offset": self.plane.offset, "fitted": self.plane.fitted,
                          "inliers": self.plane.inliers, "rms_m": self.plane.rms_m},
                "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
                "look_at": [[round(x, 5), round(y, 5)] for x, y in self.look_at], "views": self.views}
