"""Whether perception finds long thin bars turned between rotation bins, on the laminate table.

A bar of 1 x L cells (L = 10, 20, 30) with a 3 x 3 tile elsewhere, the bar turned by each yaw from
its cell's bin 0, perceived from home at the SR300-like noise, without a prior. Printed per bar and
yaw: found or not, the pose error, and the diagnostics. A 30 x 1 bar (135 mm x 4.5 mm) that a push
left turned 3-9 deg was not found at all (its pixels unexplained blobs; MuJoCo, 5 objects seed 20):
the 15 deg bins' templates match a long body only near their own angle, and a 1-cell-wide body
off its bin falls apart into 4-connected pieces.

    .venv/bin/python tests/bench_long_bars.py [--lengths 10 20 30] [--yaws 0 3 5 7 9 12]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose, pose_error  # noqa: E402
from npmo.calibration.robot_model import ToolDownIK  # noqa: E402
from npmo.perception.camera_pose import CameraPoseFromArm  # noqa: E402
from npmo.perception.config import PerceptionConfig  # noqa: E402
from npmo.perception.pipeline import Perceiver  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.runtime.bench_views import BenchViews  # noqa: E402
from npmo.runtime.config import MotionSettings  # noqa: E402
from npmo.sim_backend.depth_noise import DepthNoise  # noqa: E402
from npmo.sim_backend.scene import SceneConfig  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402

TILE = tuple((a, b) for a in range(3) for b in range(3))
CELLS = [(15, 25, 0), (50, 50, 0)]


def bar_row(length: int, yaws: list[float]) -> list[tuple[float, bool, str]]:
    """(yaw, found, what perception said) per yaw for a 1 x ``length`` bar."""
    bar = tuple((a, 0) for a in range(length))
    problem = Problem(shapes=[bar, TILE], initial=CELLS, target=CELLS)
    cfg = SceneConfig.laminate_tiles()
    cell = SimWorkcell.build(problem, config=cfg)
    c = cell.workspace.cell_size
    cam, ik = CameraPoseFromArm(cell.config.T_tool0_camera), ToolDownIK(cell.tool)
    perceiver = Perceiver(problem, cell.workspace, PerceptionConfig.for_object_height(cfg.object_height, cfg.wall_height))
    rows = []
    for yaw in yaws:
        centre = of_grid_pose(bar, CELLS[0], c)
        cell.place_objects([ContinuousPose(centre.x_m, centre.y_m, yaw), of_grid_pose(TILE, CELLS[1], c)], settle_s=0.2)
        truth = cell.ground_truth().objects
        with BenchViews(cell, cam, ik, color=True, seed=0, motion=MotionSettings()) as views:
            home = views.home()
            result = perceiver.perceive(home.noisy(DepthNoise(), np.random.default_rng(1)), home.T_base_cam)
        est = result.objects[0]
        if est.pose is None:
            said = "; ".join(f"{d.kind.value}: {d.message[:70]}" for d in result.diagnostics) or "not found"
            rows.append((yaw, False, said))
            continue
        what = f"pose {list(est.pose)}"
        if est.continuous is not None:
            mm, deg = pose_error(bar, est.continuous, truth[0].continuous)
            what += f", off by {mm * 1e3:.2f} mm, {deg:.1f} deg"
        rows.append((yaw, True, what))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--lengths", type=int, nargs="+", default=[10, 20, 30], help="bar lengths in cells")
    p.add_argument("--yaws", type=float, nargs="+", default=[0.0, 1.5, 3.0, 4.5, 6.0, 7.5, 9.0, 10.5, 12.0, 15.0],
                   help="yaws from bin 0 (deg)")
    args = p.parse_args(argv)
    print(f"long bars turned off their bin, laminate table, from home; load average {os.getloadavg()[0]:.2f}")
    for length in args.lengths:
        rows = bar_row(length, args.yaws)
        print(f"1 x {length} bar: found at {sum(f for _, f, _ in rows)} of {len(rows)} yaws")
        for yaw, found, said in rows:
            print(f"  yaw {yaw:5.1f} deg  {'found    ' if found else 'NOT FOUND'}  {said}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
