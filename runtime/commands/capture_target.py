"""``npmo capture-target``: perceive the current scene and write it as a target scenario (YAML).

In simulation (the only camera backend so far) the scene is the scenario's layout (its initial
poses, or its target with ``--layout target``) built in the MuJoCo workcell, seen by the
simulated wrist camera from home with the SR300-like noise. The camera pose comes from the arm's
joints and the mount. The written scenario has the scenario's objects and walls, with target =
what was perceived (and initial = the same: a later run perceives where it starts). Nothing is
written when an object is missing, off the grid or the poses do not make a valid layout.
"""

from __future__ import annotations

import argparse

from ._common import UsageError, refuse_existing, write_json


def register(sub) -> None:
    p = sub.add_parser("capture-target", help="perceive the scene and write it as a target scenario (YAML)",
                       description="Perceive the current scene with the wrist depth camera and write the layout as the "
                                   "target of a scenario file for a later run.")
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario whose objects and walls are on the table (.yaml or .pkl)")
    p.add_argument("--index", type=int, default=0, help="instance within the file (default 0)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.yaml", help="target scenario to write (never overwritten)")
    p.add_argument("--backend", choices=("sim",), default="sim", help="camera and arm: sim (MuJoCo; default)")
    p.add_argument("--layout", choices=("initial", "target"), default="initial",
                   help="sim: which of the scenario's layouts stands on the simulated table (default initial)")
    p.add_argument("--seed", type=int, default=0, help="sim: depth noise seed (default 0)")
    p.add_argument("--no-noise", action="store_true", help="sim: perfect depth")
    p.add_argument("--json", metavar="OUT", help="also write the perception result (poses, confidences, diagnostics) as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from npmo.policies.instance_files import read_instances, write_instances

    if not args.output.lower().endswith((".yaml", ".yml")):
        raise UsageError(f"{args.output}: the target scenario must be a .yaml or .yml file")
    refuse_existing(args.output)
    refuse_existing(args.json)
    problems = read_instances(args.scenario)
    if not 0 <= args.index < len(problems):
        raise UsageError(f"{args.scenario}: no instance {args.index} (the file holds {len(problems)})")
    problem = problems[args.index]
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
