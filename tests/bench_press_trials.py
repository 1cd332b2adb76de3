"""Press-slide-turn trials of single objects in MuJoCo: does a pressed part follow the pad, or tip?

For each shape (one-cell bars of 2 and 5 cells, a 2 x 8 bar, a 3 x 3 square, an L, a 6 x 4 tile and
a 2 x 13 bar), three moves: an L-shaped slide (3 cm along x, then 2 cm along y), a quarter turn about
the pressed point, and a long L-shaped slide (13.5 cm, then 9 cm: the length of a planner's path
across the grid, where a pad that creeps over the top walks off its edge), each pressed with the
compliant press (``Waypoint.press_force``) as the runtime's push paths are. Reported per trial: how the move ended, the pressed point's final error (mm), the
turn's error (deg) and the largest tilt of the part during the move (deg). A trial is bad when the
move did not reach its end, the error exceeds 1 mm or 1 deg, or the part tilted past 5 deg.

    .venv/bin/python tests/bench_press_trials.py --table slick            # the simulation's default
    .venv/bin/python tests/bench_press_trials.py --table laminate --json out.json   # a real table
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from npmo.calibration.robot_model import pad_target  # noqa: E402
from npmo.calibration.workspace import object_pose_in_base  # noqa: E402
from npmo.drivers import Waypoint  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.runtime.push_path import press_point  # noqa: E402
from npmo.sim_backend import sim_arm  # noqa: E402
from npmo.sim_backend.scene import SceneConfig  # noqa: E402
from npmo.sim_backend.sim_arm import SimArm  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402


def rect(w: int, h: int) -> tuple[tuple[int, int], ...]:
    return tuple((a, b) for a in range(w) for b in range(h))


SHAPES = {"bar 1x2": rect(1, 2), "bar 1x5": rect(1, 5), "bar 2x8": rect(2, 8), "square 3x3": rect(3, 3),
          "L": tuple(list(rect(1, 4)) + [(1, 0), (2, 0)]), "tile 6x4": rect(6, 4), "bar 2x13": rect(2, 13)}
MOVES = ("slide", "turn", "long")
TABLES = {"slick": SceneConfig, "laminate": SceneConfig.laminate_tiles}
POSE = (30, 30, 0)
LONG_POSE = (12, 12, 0)  # the long slide's start: its end stays on the grid
LIFT_M = 0.02


class TiltWatch:
    """The largest tilt (deg) of one body over every physics step while installed."""

    def __init__(self, body_id: int):
        self.body_id, self.max_deg = body_id, 0.0
        self._step = sim_arm.mujoco.mj_step

    def __enter__(self) -> "TiltWatch":
        def step(model, data):
            self._step(model, data)
            r22 = data.xmat[self.body_id][8]
            self.max_deg = max(self.max_deg, math.degrees(math.acos(min(1.0, float(r22)))))

        sim_arm.mujoco.mj_step = step
        return self

    def __exit__(self, *exc) -> None:
        sim_arm.mujoco.mj_step = self._step


def trial(config: SceneConfig, shape, move: str, force: float, depth: float) -> dict:
    pose = LONG_POSE if move == "long" else POSE
    cell = SimWorkcell.build(Problem(shapes=[shape], initial=[pose], target=[pose]), config=config)
    cell.settle(0.2)
    arm = SimArm(cell)
    arm.connect()
    u, v = press_point(shape, cell.workspace.cell_size)
    t0 = object_pose_in_base(cell.workspace, shape, pose)
    pressed = (t0 @ np.array([u, v, 0.0, 1.0]))[:3]
    h = config.object_height
    z = h - depth

    def at(offset, yaw: float, speed: float, press: bool) -> Waypoint:
        return Waypoint(pad_target(pressed + offset, yaw), speed, 0.3, press_force=force if press else None)

    path = [at((0, 0, h + LIFT_M), 0.0, 0.1, False), at((0, 0, z), 0.0, 0.03, True)]
    if move == "slide":
        want_xy, want_yaw = np.array([0.03, 0.02]), 0.0
        path += [at((0.03, 0, z), 0.0, 0.05, True), at((0.03, 0.02, z), 0.0, 0.05, True)]
    elif move == "long":
        want_xy, want_yaw = np.array([0.135, 0.09]), 0.0
        path += [at((0.135, 0, z), 0.0, 0.05, True), at((0.135, 0.09, z), 0.0, 0.05, True)]
    else:
        want_xy, want_yaw = np.zeros(2), math.pi / 2
        path += [at((0, 0, z), k * math.pi / 12, 0.05, True) for k in range(1, 7)]
    path.append(at((want_xy[0], want_xy[1], h + LIFT_M), want_yaw, 0.05, False))
    with TiltWatch(int(cell.index.object_body_ids[0])) as tilt:
        result = arm.move_path(path)
    cell.settle(0.3)
    arm.close()
    t1 = cell.index.object_pose(cell.data, 0)
    error_mm = float(np.linalg.norm((t1 @ np.array([u, v, 0.0, 1.0]))[:2] - (pressed[:2] + want_xy)) * 1000)
    turned = math.atan2(t1[1, 0], t1[0, 0]) - math.atan2(t0[1, 0], t0[0, 0])
    yaw_error = math.degrees((turned - want_yaw + math.pi) % (2 * math.pi) - math.pi)
    row = {"move": move, "outcome": result.outcome.value, "error_mm": round(error_mm, 3),
           "yaw_error_deg": round(yaw_error, 2), "max_tilt_deg": round(tilt.max_deg, 2)}
    row["bad"] = row["outcome"] != "reached" or error_mm > 1.0 or abs(yaw_error) > 1.0 or tilt.max_deg > 5.0
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--table", choices=sorted(TABLES), default="slick",
                   help="slick: SceneConfig's defaults; laminate: SceneConfig.laminate_tiles() (a real table)")
    p.add_argument("--force", type=float, default=3.0, help="press force, N (default 3, the runtime's)")
    p.add_argument("--depth", type=float, default=0.003, help="m the pad is commanded below the top (default 0.003)")
    p.add_argument("--timestep", type=float, help="s, the physics step instead of the table's (to compare)")
    p.add_argument("--json", metavar="OUT", help="the trials as JSON (never overwritten)")
    args = p.parse_args(argv)
    if args.json and os.path.exists(args.json):
        print(f"bench_press_trials: {args.json} exists; choose another file (nothing is overwritten)", file=sys.stderr)
        return 2
    config = TABLES[args.table]()
    if args.timestep is not None:
        config = dataclasses.replace(config, timestep=args.timestep)
    print(f"press trials on the {args.table} table: objects {config.object_height * 1000:g} mm tall, friction "
          f"{config.table_friction[0]:g}, step {config.timestep * 1e3:g} ms, press {args.force:g} N commanded {args.depth * 1000:g} mm into the top; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'shape':12s} {'move':6s} {'outcome':16s} {'error mm':>9s} {'yaw deg':>8s} {'max tilt':>9s}")
    rows = []
    for name, shape in SHAPES.items():
        for move in MOVES:
            row = {"shape": name, **trial(config, shape, move, args.force, args.depth)}
            rows.append(row)
            print(f"{name:12s} {move:6s} {row['outcome']:16s} {row['error_mm']:9.2f} {row['yaw_error_deg']:8.2f} "
                  f"{row['max_tilt_deg']:9.2f}{'  BAD' if row['bad'] else ''}", flush=True)
    bad = sum(r["bad"] for r in rows)
    print(f"bad trials: {bad} of {len(rows)} (error > 1 mm or 1 deg, tilt > 5 deg, or the move did not reach its end)")
    if args.json:
        with open(args.json, "x") as f:
            json.dump({"table": args.table, "force_n": args.force, "depth_m": args.depth,
                       "load_average": os.getloadavg()[0], "trials": rows, "bad": bad}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
