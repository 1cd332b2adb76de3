"""Can the UR3 put its tool pad, vertical, over every cell of the grid?

``check_workspace`` solves the tool-down IK at every cell centre (or a chosen subset) for each
height and yaw, warm-starting along a serpentine (boustrophedon) path over the cells, so every
configuration it accepts lies on one continuous IK branch (elbow up, wrist down) reached from
``home_configuration()`` - the branch a streamed push path would stay on. A cell is reachable
when the IK converges (pad within ``position_tolerance_m`` and ``orientation_tolerance_rad``),
the joints are inside their limits, no two links (nor the tool rod and a link) collide, and no
link but ``base_link`` reaches down to the table (z <= 0; the tool rod and pad are exempt).

Run ``python -m npmo.calibration.reachability --json`` for the default workspace's report.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from npmo.calibration.robot_model import (
    JOINT_NAMES,
    TABLE_GEOMETRY,
    ToolDownIK,
    UR3Kinematics,
    home_configuration,
    pad_target,
)
from npmo.calibration.tool import ToolSpec
from npmo.calibration.workspace import Workspace

DEFAULT_PRESS_HEIGHT_M = 0.003  # pad face 3 mm above the table: the lowest a press can go
DEFAULT_APPROACH_HEIGHT_M = 0.06


@dataclass
class UnreachableCell:
    i: int
    j: int
    height: float
    yaw: float
    reason: str  # "ik" (no convergence), "limits", "self_collision", "table"
    position_error_m: float
    orientation_error_rad: float
    detail: str = ""

    def to_dict(self) -> dict:
        return {
            "i": self.i,
            "j": self.j,
            "height": self.height,
            "yaw": self.yaw,
            "reason": self.reason,
            "position_error_m": self.position_error_m,
            "orientation_error_rad": self.orientation_error_rad,
            "detail": self.detail,
        }


@dataclass
class ReachabilityReport:
    grid_size: int
    cell_size: float
    heights: tuple[float, ...]
    yaws: tuple[float, ...]
    checked: int  # (cell, height, yaw) combinations checked
    reachable_count: int
    unreachable: list[UnreachableCell]
    # Over the reachable checks:
    worst_position_error_m: float
    worst_orientation_error_rad: float
    min_joint_limit_margin_rad: float
    min_abs_elbow_rad: float  # near 0: the elbow nearly straight (close to singular)
    min_jacobian_singular_value: float
    elapsed_s: float
    collision_backend: str
    mean_iterations: float
    reachable_mask: np.ndarray = field(repr=False)  # (len(heights), len(yaws), M, M); False where unchecked
    checked_mask: np.ndarray = field(repr=False)

    @property
    def all_reachable(self) -> bool:
        return self.reachable_count == self.checked

    @property
    def fraction_reachable(self) -> float:
        return self.reachable_count / self.checked if self.checked else 0.0

    def unreachable_cells(self) -> set[tuple[int, int]]:
        return {(u.i, u.j) for u in self.unreachable}

    def to_dict(self) -> dict:
        return {
            "grid_size": self.grid_size,
            "cell_size": self.cell_size,
            "heights": list(self.heights),
            "yaws": list(self.yaws),
            "checked": self.checked,
            "reachable_count": self.reachable_count,
            "fraction_reachable": self.fraction_reachable,
            "all_reachable": self.all_reachable,
            "unreachable_cell_count": len(self.unreachable_cells()),
            "unreachable": [u.to_dict() for u in self.unreachable],
            "worst_position_error_m": self.worst_position_error_m,
            "worst_orientation_error_rad": self.worst_orientation_error_rad,
            "min_joint_limit_margin_rad": self.min_joint_limit_margin_rad,
            "min_abs_elbow_rad": self.min_abs_elbow_rad,
            "min_jacobian_singular_value": self.min_jacobian_singular_value,
            "mean_iterations": self.mean_iterations,
            "elapsed_s": self.elapsed_s,
            "collision_backend": self.collision_backend,
            "joint_names": list(JOINT_NAMES),
        }


def serpentine(cells) -> list[tuple[int, int]]:
    """Order cells row by row (first index), alternating the column direction."""
    rows: dict[int, list[int]] = {}
    for i, j in cells:
        rows.setdefault(int(i), []).append(int(j))
    out: list[tuple[int, int]] = []
    for k, i in enumerate(sorted(rows)):
        js = sorted(set(rows[i]), reverse=bool(k % 2))
        out.extend((i, j) for j in js)
    return out


def _reason(kin: UR3Kinematics, q: np.ndarray) -> tuple[str, str] | None:
    hits = kin.collisions(q)
    self_hits = [p for p in hits if TABLE_GEOMETRY not in p]
    if self_hits:
        return "self_collision", ",".join("/".join(p) for p in self_hits)
    if hits:
        return "table", ",".join(p[0] for p in hits)
    return None


def check_workspace(
    workspace: Workspace | None = None,
    tool: ToolSpec | None = None,
    heights: tuple[float, ...] = (DEFAULT_PRESS_HEIGHT_M, DEFAULT_APPROACH_HEIGHT_M),
    yaws: tuple[float, ...] = (0.0,),
    cells=None,
    position_tolerance_m: float = 1e-4,
    orientation_tolerance_rad: float = 0.01,
    ik: ToolDownIK | None = None,
    kinematics: UR3Kinematics | None = None,
    q_start=None,
) -> ReachabilityReport:
    """Check every cell centre (or ``cells``, an iterable of (i, j)) at each height (pad face
    above the table, m) and yaw (of the pad about base z, rad). ``ik`` / ``kinematics`` may be
    passed to reuse loaded models (they must use the same ``tool``)."""
    workspace = workspace if workspace is not None else Workspace()
    tool = tool if tool is not None else ToolSpec()
    ik = ik if ik is not None else ToolDownIK(tool=tool)
    kin = kinematics if kinematics is not None else UR3Kinematics(tool=tool)
    m = workspace.grid_size
    order = serpentine(cells if cells is not None else ((i, j) for i in range(m) for j in range(m)))
    for i, j in order:
        if not (0 <= i < m and 0 <= j < m):
            raise ValueError(f"cell ({i}, {j}) is outside the {m} x {m} grid")
    heights = tuple(float(h) for h in heights)
    yaws = tuple(float(y) for y in yaws)
    lo = np.asarray(kin.limits.position_lower)
    hi = np.asarray(kin.limits.position_upper)
    reach = np.zeros((len(heights), len(yaws), m, m), dtype=bool)
    checked = np.zeros_like(reach)
    unreachable: list[UnreachableCell] = []
    worst_pe = worst_oe = 0.0
    min_margin = min_elbow = min_sv = math.inf
    iterations = 0
    n = 0
    solve_tol = position_tolerance_m / 10.0  # solve a little tighter: a better warm start
    solve_otol = min(orientation_tolerance_rad, 1e-3)
    t0 = time.perf_counter()
    q_home = home_configuration(tool) if q_start is None else np.asarray(q_start, dtype=float)
    for hk, h in enumerate(heights):
        for yk, yaw in enumerate(yaws):
            q_seed = q_home.copy()
            for idx, (i, j) in enumerate(order):
                target = pad_target(workspace.cell_centre_base(i, j, h), yaw)
                res = ik.solve(target, q_seed, max_iterations=300 if idx == 0 else 100, tolerance=solve_tol, orientation_tolerance=solve_otol)
                iterations += res.iterations
                n += 1
                checked[hk, yk, i, j] = True
                pe, oe = res.position_error_m, res.orientation_error_rad
                ok_pose = pe <= position_tolerance_m and oe <= orientation_tolerance_rad
                within = bool(np.all(res.q >= lo) and np.all(res.q <= hi))
                if not ok_pose:
                    unreachable.append(UnreachableCell(i, j, h, yaw, "ik", pe, oe))
                    continue  # keep the last good seed
                q_seed = res.q
                if not within:
                    unreachable.append(UnreachableCell(i, j, h, yaw, "limits", pe, oe))
                    continue
                why = _reason(kin, res.q)
                if why is not None:
                    unreachable.append(UnreachableCell(i, j, h, yaw, why[0], pe, oe, why[1]))
                    continue
                reach[hk, yk, i, j] = True
                worst_pe = max(worst_pe, pe)
                worst_oe = max(worst_oe, oe)
                min_margin = min(min_margin, float(np.min(np.minimum(res.q - lo, hi - res.q))))
                min_elbow = min(min_elbow, abs(float(res.q[2])))
                min_sv = min(min_sv, float(np.linalg.svd(kin.jacobian(res.q), compute_uv=False)[-1]))
    elapsed = time.perf_counter() - t0
    return ReachabilityReport(
        grid_size=m,
        cell_size=workspace.cell_size,
        heights=heights,
        yaws=yaws,
        checked=n,
        reachable_count=int(reach.sum()),
        unreachable=unreachable,
        worst_position_error_m=worst_pe,
        worst_orientation_error_rad=worst_oe,
        min_joint_limit_margin_rad=min_margin if n else math.nan,
        min_abs_elbow_rad=min_elbow,
        min_jacobian_singular_value=min_sv,
        elapsed_s=elapsed,
        collision_backend=kin.collision_backend,
        mean_iterations=iterations / n if n else 0.0,
        reachable_mask=reach,
        checked_mask=checked,
    )


def workspace_centred(centre_x: float, cell_size: float, grid_size: int = 64, centre_y: float = 0.0) -> Workspace:
    """An axis-aligned grid on the table centred at (centre_x, centre_y) in the base frame."""
    half = grid_size * cell_size / 2
    t = np.eye(4)
    t[:3, 3] = (centre_x - half, centre_y - half, 0.0)
    return Workspace(T_base_grid=t, cell_size=cell_size, grid_size=grid_size)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Check that the UR3 reaches every grid cell with the tool vertical.")
    p.add_argument("--centre-x", type=float, default=None, help="grid centre, m in front of the base (default: Workspace())")
    p.add_argument("--cell-size", type=float, default=None)
    p.add_argument("--grid-size", type=int, default=64)
    p.add_argument("--heights", type=float, nargs="+", default=[DEFAULT_PRESS_HEIGHT_M, DEFAULT_APPROACH_HEIGHT_M])
    p.add_argument("--yaws", type=float, nargs="+", default=[0.0])
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    a = p.parse_args(argv)
    ws = Workspace()
    if a.centre_x is not None or a.cell_size is not None or a.grid_size != ws.grid_size:
        cx = a.centre_x if a.centre_x is not None else float(ws.cell_centre_base(ws.grid_size / 2 - 0.5, ws.grid_size / 2 - 0.5)[0])
        ws = workspace_centred(cx, a.cell_size if a.cell_size is not None else ws.cell_size, a.grid_size)
    rep = check_workspace(ws, heights=tuple(a.heights), yaws=tuple(a.yaws))
    if a.json:
        json.dump(rep.to_dict(), sys.stdout, indent=2)
        print()
    else:
        d = rep.to_dict()
        print(f"{d['reachable_count']}/{d['checked']} reachable ({100 * d['fraction_reachable']:.2f} %), "
              f"{d['unreachable_cell_count']} unreachable cells, worst errors {d['worst_position_error_m']:.2e} m / "
              f"{d['worst_orientation_error_rad']:.2e} rad, {d['elapsed_s']:.1f} s ({d['collision_backend']})")
    return 0 if rep.all_reachable else 1


if __name__ == "__main__":
    raise SystemExit(main())
