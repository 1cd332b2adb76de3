"""How well small tiles' yaw is measured from home, and fused with views from straight above at
several heights (the cycle's close look, ``motion.close_look_height_m``), on the laminate table.

Eight tiles of 1 to 4 cells, each placed up to 1 mm and 7 deg off its cell, are perceived from home
at the SR300-like noise, then with one view from above each tile at the pad's height ``z`` fused in.
Reported per view: the yaw error (median, p95, max), perception's one-sigma yaw (median) and the
error over sigma (p95: about 2 when the sigma is honest).

    .venv/bin/python tests/bench_close_look.py --trials 3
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


def rect(w: int, h: int) -> tuple[tuple[int, int], ...]:
    return tuple((a, b) for a in range(w) for b in range(h))


SHAPES = [rect(1, 1), rect(1, 2), rect(2, 1), rect(1, 3), rect(1, 2), rect(1, 1), rect(2, 2), rect(1, 2)]
CELLS = [(10 + 14 * (k % 4), 15 + 20 * (k // 4), 0) for k in range(len(SHAPES))]
HEIGHTS = (None, 0.30, 0.20, 0.15)  # the pad's height for the views from above (None: home's frame alone)


def trial(k: int, rng: np.random.Generator, rows: dict[str, list[tuple[float, float]]]) -> None:
    problem = Problem(shapes=SHAPES, initial=CELLS, target=CELLS)
    cfg = SceneConfig.laminate_tiles()
    cell = SimWorkcell.build(problem, config=cfg)
    c = cell.workspace.cell_size
    poses = []
    for shape, pose in zip(SHAPES, CELLS):
        n = of_grid_pose(shape, pose, c)
        poses.append(ContinuousPose(n.x_m + rng.uniform(-1, 1) * 1e-3, n.y_m + rng.uniform(-1, 1) * 1e-3,
                                    rng.uniform(-7, 7)))
    cell.place_objects(poses, settle_s=0.2)
    truth = cell.ground_truth().objects
    cam, ik = CameraPoseFromArm(cell.config.T_tool0_camera), ToolDownIK(cell.tool)
    perceiver = Perceiver(problem, cell.workspace, PerceptionConfig.for_object_height(cfg.object_height, cfg.wall_height))
    noise = DepthNoise()
    for z in HEIGHTS:
        label = "home" if z is None else f"above, pad {z:.2f} m"
        motion = MotionSettings() if z is None else MotionSettings(home_position_m=(0.31, 0.0, z))
        with BenchViews(cell, cam, ik, color=True, seed=k, motion=motion) as views:
            home = views.home()
            noise_rng = np.random.default_rng([k, 1])
            extra = []
            if z is not None:
                for o in truth:
                    v = views.above(o.continuous.x_m, o.continuous.y_m)
                    if v is not None:
                        extra.append((v.noisy(noise, noise_rng), v.T_base_cam))
            result = perceiver.perceive(home.noisy(noise, noise_rng), home.T_base_cam, extra_views=tuple(extra))
        for i, (est, t) in enumerate(zip(result.objects, truth)):
            if est.continuous is not None:
                _, yaw = pose_error(SHAPES[i], est.continuous, t.continuous)
                rows.setdefault(label, []).append((abs(yaw), est.continuous.sigma_yaw_deg))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=3, help="layouts (8 tiles each; default 3)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rows: dict[str, list[tuple[float, float]]] = {}
    for k in range(args.trials):
        trial(k, rng, rows)
        print(f"layout {k + 1}/{args.trials} perceived", flush=True)
    print(f"small tiles' yaw on the laminate table, {args.trials} layouts of {len(SHAPES)}; load average "
          f"{os.getloadavg()[0]:.2f}")
    print(f"{'view':20s} {'tiles':>5s} {'err median':>10s} {'p95':>6s} {'max':>6s} {'sigma median':>12s} {'err/sigma p95':>13s}")
    for label, r in rows.items():
        err, sig = np.array([e for e, _ in r]), np.array([s for _, s in r])
        print(f"{label:20s} {len(r):5d} {np.median(err):10.2f} {np.percentile(err, 95):6.2f} {err.max():6.2f} "
              f"{np.median(sig):12.2f} {np.percentile(err / np.maximum(sig, 1e-9), 95):13.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
