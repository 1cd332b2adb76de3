"""Statistics of instance sets, side by side with the published SceneMover test sets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid_world import GridWorld
from .lower_bound import dependency_edges, lower_bound
from .problem import Problem

# grid-world.md, "Instances like the published ones" (20 instances per object count).
PUBLISHED = {
    5: {"mean_area": 50.0, "blocking_pairs": 1.0, "lower_bound": 5.0},
    10: {"blocking_pairs": 3.5, "lower_bound": 10.1},
    15: {"blocking_pairs": 6.7, "lower_bound": 15.3},
    20: {"mean_area": 26.0, "blocking_pairs": 10.0, "lower_bound": 20.3},
}
PUBLISHED_WALL_CELLS = "about 100-800"
PUBLISHED_INFEASIBLE = "about 1 in 6 (10-20 objects)"


@dataclass(frozen=True)
class InstanceStats:
    objects: int
    mean_area: float
    wall_cells: int
    blocking_pairs: int
    lower_bound: int
    infeasible: bool
    non_rectangular: int


def instance_stats(problem: Problem) -> InstanceStats:
    areas = [len(s) for s in problem.shapes]
    non_rect = 0
    for s in problem.shapes:
        a = [c[0] for c in s]
        b = [c[1] for c in s]
        if len(s) != (max(a) - min(a) + 1) * (max(b) - min(b) + 1):
            non_rect += 1
    return InstanceStats(
        objects=problem.num_objects,
        mean_area=float(np.mean(areas)),
        wall_cells=len(problem.walls),
        blocking_pairs=len(dependency_edges(problem.shapes, problem.initial, problem.target)),
        lower_bound=lower_bound(problem.shapes, problem.initial, problem.target),
        infeasible=bool(GridWorld(problem).infeasible_objects()),
        non_rectangular=non_rect,
    )


def summarize(problems: list[Problem]) -> dict[int, dict[str, float]]:
    """Per object count: instances, mean area, walls (mean, min, max), blocking pairs, LB, infeasible."""
    by_n: dict[int, list[InstanceStats]] = {}
    for p in problems:
        st = instance_stats(p)
        by_n.setdefault(st.objects, []).append(st)
    out = {}
    for n, rows in sorted(by_n.items()):
        walls = [r.wall_cells for r in rows]
        out[n] = {
            "instances": len(rows),
            "mean_area": float(np.mean([r.mean_area for r in rows])),
            "wall_cells_mean": float(np.mean(walls)),
            "wall_cells_min": int(min(walls)),
            "wall_cells_max": int(max(walls)),
            "blocking_pairs": float(np.mean([r.blocking_pairs for r in rows])),
            "lower_bound": float(np.mean([r.lower_bound for r in rows])),
            "infeasible_fraction": float(np.mean([r.infeasible for r in rows])),
            "non_rectangular_fraction": float(sum(r.non_rectangular for r in rows) / (n * len(rows))),
        }
    return out


def format_summary(summary: dict[int, dict[str, float]]) -> str:
    """A table of the statistics with the published figures in brackets where known."""
    def pub(n: int, key: str) -> str:
        v = PUBLISHED.get(n, {}).get(key)
        return f" ({v:g})" if v is not None else ""

    lines = [
        "objects  instances  mean area (pub)  walls mean [min-max]  blocking pairs (pub)  LB (pub)     infeasible  non-rect",
    ]
    for n, s in summary.items():
        lines.append(
            f"{n:7d}  {s['instances']:9d}  {s['mean_area']:6.1f}{pub(n, 'mean_area'):9s}"
            f"  {s['wall_cells_mean']:5.0f} [{s['wall_cells_min']}-{s['wall_cells_max']}]".ljust(20 + 41)
            + f"  {s['blocking_pairs']:5.2f}{pub(n, 'blocking_pairs'):15s}"
            f"  {s['lower_bound']:5.2f}{pub(n, 'lower_bound'):7s}"
            f"  {s['infeasible_fraction']:9.0%}  {s['non_rectangular_fraction']:7.0%}"
        )
    lines.append(f"published: walls {PUBLISHED_WALL_CELLS} cells; infeasible {PUBLISHED_INFEASIBLE}; mean area 50 -> 26 cells")
    return "\n".join(lines)
