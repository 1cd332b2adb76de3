"""Perception's settings: the height map's, the table plane fit's, matching's and the pipeline's own."""

from __future__ import annotations

from dataclasses import dataclass, field

from .height_map import OBJECT_HEIGHT_M, WALL_HEIGHT_M, HeightMapConfig
from .matching import MatchConfig
from .table_plane import PlaneFitConfig


@dataclass(frozen=True)
class PerceptionConfig:
    """Perception's settings. Those that follow the objects' height (the height map's top and wall-face
    heights, the plane fit's window, ``free_margin_m``) are derived from it by ``for_object_height``;
    the defaults are ``for_object_height(OBJECT_HEIGHT_M)``, the workcell's."""

    height: HeightMapConfig = field(default_factory=HeightMapConfig)
    plane: PlaneFitConfig = field(default_factory=lambda: PlaneFitConfig(window_m=OBJECT_HEIGHT_M / 2))
    match: MatchConfig = field(default_factory=MatchConfig)
    top_fraction: float = 0.5  # a cell is on top of something above this share of high points
    min_top_points: int = 2  # and has at least this many of them
    blob_min_area: float = 2.0  # unexplained regions at least this big (cells) are reported as blobs
    low_confidence: float = 0.3  # an estimate less confident than this (0..1) is reported as doubtful
    plane_max_tilt_deg: float = 2.0  # the fitted table may differ this much from the calibrated one
    plane_max_offset_m: float = 0.005  # and lie this far above or below it at the grid's origin
    object_height_m: float = OBJECT_HEIGHT_M  # the objects' height (the workcell's boxes)
    edge_cells: float = 0.2  # the height map drops pixels beside an edge: about one pixel (0.9 mm at 0.42 m)
    # An unobserved cell's pixel at an object top's height that saw this much beyond it saw no top there;
    # this much before it, something nearer hides where a top would be. A quarter of an object: several
    # times the depth noise (0.7 mm at 0.42 m) for objects of 1 cm and more, and short of half an object
    # (where the height map tells top from table)
    free_margin_m: float = OBJECT_HEIGHT_M / 4

    @classmethod
    def for_object_height(cls, height_m: float, wall_height_m: float = WALL_HEIGHT_M) -> "PerceptionConfig":
        """The defaults, for objects ``height_m`` tall (and walls ``wall_height_m`` tall): tops are points
        above half an object, the table plane is fitted to points below that, walls' faces are points
        beside a wall above midway from an object's top to a wall's."""
        if not 0 < height_m < wall_height_m:
            raise ValueError(f"object height {height_m} m: perception needs objects lower than the walls "
                             f"({wall_height_m} m)")
        return cls(height=HeightMapConfig.for_heights(height_m, wall_height_m),
                   plane=PlaneFitConfig(window_m=height_m / 2), object_height_m=height_m, free_margin_m=height_m / 4)
