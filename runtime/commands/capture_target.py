"""``npmo capture-target``: perceive the current scene and write it as a target scenario (YAML).

In simulation (the default) the scene is the scenario's layout (its initial poses, or its target
with ``--layout target``) built in the MuJoCo workcell, seen by the simulated wrist camera from
home with the SR300-like noise. With ``--config FILE`` (a ``backend: ur3`` workcell config) it is
the real table: the config and calibration are validated, the arm and camera connected, and when
the pad is not already at home the path there is checked and shown and the operator must type
``move`` before it is taken. The camera pose comes from the arm's joints and the mount. The written scenario has the scenario's objects and walls, with target =
what was perceived (and initial = the same: a later run perceives where it starts). Nothing is
written when an object is missing, off the grid or the poses do not make a valid layout.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from ._common import UsageError, add_set_option, refuse_existing, seed, write_json


def register(sub) -> None:
    p = sub.add_parser("capture-target", help="perceive the scene and write it as a target scenario (YAML)",
                       description="Perceive the current scene with the wrist depth camera and write the layout as the "
                                   "target of a scenario file for a later run.")
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario whose objects and walls are on the table (.yaml or .pkl)")
    p.add_argument("--index", type=int, default=0, help="instance within the file (default 0)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.yaml", help="target scenario to write (never overwritten)")
    p.add_argument("--backend", choices=("sim",), default="sim", help="camera and arm: sim (MuJoCo; default)")
    p.add_argument("--config", metavar="FILE", help="perceive at the real workcell of this config (backend ur3) "
                                                   "instead of in simulation; asks before the arm moves")
    add_set_option(p)
    p.add_argument("--layout", choices=("initial", "target"), default="initial",
                   help="sim: which of the scenario's layouts stands on the simulated table (default initial)")
    p.add_argument("--seed", type=seed, default=0, help="sim: depth noise seed (default 0)")
    p.add_argument("--no-noise", action="store_true", help="sim: perfect depth")
    p.add_argument("--json", metavar="OUT", help="also write the perception result (poses, confidences, diagnostics) as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.policies.instance_files import read_instances, write_instances

    if not args.output.lower().endswith((".yaml", ".yml")):
        raise UsageError(f"{args.output}: the target scenario must be a .yaml or .yml file")
    refuse_existing(args.output)
    refuse_existing(args.json)
    problems = read_instances(args.scenario)
    if not 0 <= args.index < len(problems):
        raise UsageError(f"{args.scenario}: no instance {args.index} (the file holds {len(problems)})")
    problem = problems[args.index]
    if args.config:
        result = _perceive_workcell(problem, args.config, args.set)
        if result is None:
            return 1
    else:
        result = _perceive_sim(problem, args.layout, args.seed, not args.no_noise)
    print(result.summary())
    if args.json:
        write_json(args.json, result.to_json(), indent=1)
    blocking = [d for d in result.diagnostics if d.blocking]
    if result.layout is None or blocking:
        what = "; ".join(f"{d.kind.value}: {d.message}" for d in blocking) or "incomplete layout"
        print(f"npmo capture-target: nothing written: {what}")
        return 1
    poses = result.layout.initial
    target = problem.with_initial(poses)
    from npmo.policies.problem import Problem

    captured = Problem(target.shapes, poses, poses, target.walls, target.grid_size, target.cell_size, target.names, target.slots)
    write_instances(args.output, [captured])
    low = min((o.confidence for o in result.objects), default=1.0)
    print(f"wrote the perceived layout of {problem.num_objects} objects as the target of {args.output} "
          f"(lowest confidence {low:.2f}, {result.timings_ms.get('total', 0):.1f} ms)")
    return 0


def _perceive_sim(problem, layout: str, seed: int, noise: bool):
    from npmo.perception.camera_pose import CameraPoseFromArm
    from npmo.perception.pipeline import Perceiver
    from npmo.sim_backend.depth_noise import DepthNoise
    from npmo.sim_backend.sim_arm import SimArm
    from npmo.sim_backend.sim_camera import SimDepthCamera
    from npmo.sim_backend.workcell import SimWorkcell

    cell = SimWorkcell.build(problem, problem.initial if layout == "initial" else problem.target)
    with SimArm(cell) as arm, SimDepthCamera(cell, DepthNoise(enabled=noise), seed=seed) as cam:
        q = arm.state().q
        frame = cam.read()
    t_base_cam = CameraPoseFromArm(cell.config.T_tool0_camera)(q)
    return Perceiver(problem, cell.workspace).perceive(frame, t_base_cam)


HOME_TOLERANCE_M = 0.005


def _perceive_workcell(problem, config_path: str, settings: Sequence[str] = ()):
    """One look from home at the real workcell (None when the operator did not confirm a needed move)."""
    import sys

    import numpy as np

    from npmo.drivers.errors import DriverError, PathRejected
    from npmo.perception.camera_pose import CameraPoseFromArm
    from npmo.perception.pipeline import Perceiver
    from npmo.runtime.perception_overrides import perception_config
    from npmo.runtime.operator_console import confirm

    from .run import CONFIRM_WORD, connect_or_explain, default_client_log, load_workcell_config, open_checked_workcell

    config = load_workcell_config(config_path, settings)
    cell = open_checked_workcell(config, default_client_log())
    connect_or_explain(cell)
    try:
        for line in cell.report():
            print(f"  {line}", flush=True)
        try:
            path = cell.first_motion(config.scene.object_height_m)
        except PathRejected as exc:
            print(f"npmo capture-target: the path home is refused: {exc}")
            return None
        here = cell.arm.state().T_base_tcp[:3, 3]
        home = path[-1].T_base_tcp[:3, 3]
        if np.linalg.norm(here - home) > HOME_TOLERANCE_M:
            lines = [f"the pad goes home to ({home[0]:+.3f}, {home[1]:+.3f}, {home[2]:+.3f}) m in {len(path)} waypoints "
                     f"at {max(w.speed for w in path)} m/s (checked), then the camera looks"]
            if not confirm(lines, CONFIRM_WORD, sys.stdin, sys.stdout):
                print("npmo capture-target: not confirmed; nothing moved")
                return None
            now = cell.arm.state().T_base_tcp[:3, 3]
            if np.linalg.norm(now - here) > HOME_TOLERANCE_M / 2:  # jogged while the question waited
                print(f"npmo capture-target: the pad moved {np.linalg.norm(now - here) * 1e3:.1f} mm while waiting for the "
                      "confirmation; the path shown no longer starts there: nothing moved, run it again")
                return None
            problems = cell.not_ready()
            if problems:
                print(f"npmo capture-target: not moving: {'; '.join(problems)}")
                return None
            moved = cell.arm.move_path(path)
            if not moved.reached:
                print(f"npmo capture-target: the move home ended {moved.outcome.value}: {moved.reason}")
                return None
        q = cell.arm.state().q
        frame = cell.camera.read()
    except DriverError as exc:
        print(f"npmo capture-target: the hardware failed: {exc}")
        return None
    finally:
        cell.close()
    t_base_cam = CameraPoseFromArm(cell.calibration.T_tool0_camera)(q)
    scene = config.scene
    perceiver = Perceiver(problem, cell.workspace, perception_config(config, scene.object_height_m, scene.wall_height_m))
    return perceiver.perceive(frame, t_base_cam)
