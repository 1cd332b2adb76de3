"""``npmo plan``: run a planner on one instance and print the layout before and after."""

from __future__ import annotations

import argparse

from npmo.policies.generator import generate_problem
from npmo.policies.grid_world import GridWorld, Primitive
from npmo.policies.instance_files import read_instances
from npmo.policies.lower_bound import lower_bound
from npmo.policies.text_view import OBJECT_SYMBOLS, grid_text, side_by_side
from npmo.policies.warm_up import compile_kernels, notify_stderr

from ._common import UsageError, add_planner_options, planner_factory, positive_int, seed


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan one instance (a file's or a generated one) and show before/after grids",
                       description="Run a planner on one instance and print the layout before and after, with every move.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--instances", metavar="FILE", help="instance file (.pkl SceneMover or .yaml scenario)")
    src.add_argument("--objects", type=positive_int, default=10, help="generate an instance with this many objects (default 10)")
    p.add_argument("--index", type=int, default=0, help="instance index within --instances (default 0)")
    p.add_argument("--seed", type=seed, default=1, help="seed for the generator and the planner (default 1)")
    add_planner_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    if args.instances:
        problems = read_instances(args.instances)
        if not 0 <= args.index < len(problems):
            raise UsageError(f"{args.instances}: no instance {args.index} (the file holds {len(problems)})")
        problem, origin = problems[args.index], f"{args.instances} instance {args.index}"
    else:
        problem = generate_problem(args.objects, np.random.default_rng([args.seed, args.objects, 0]))
        origin = f"generated, {args.objects} objects, seed {args.seed}"
    world = GridWorld(problem)
    state = world.initial_state()
    before = grid_text(world, state)
    lb = lower_bound(problem.shapes, problem.initial, problem.target)
    print(f"instance: {origin}; {problem.num_objects} objects, {len(problem.walls)} wall cells, lower bound {lb}")
    blocked = world.infeasible_objects()
    if blocked:
        names = ", ".join(problem.names[i] for i in blocked)
        print(f"infeasible: {names} cannot reach the target even alone (walls); not pushing")
        print(before)
        return 1
    if world.at_target(state).all():
        print("already solved: every object is at its target; nothing to push")
        print(before)
        return 0
    planner = planner_factory(args)()
    compile_kernels(notify_stderr)  # said when slow (a first run); then no decision pays for it
    planner.reset(world, seed=args.seed)
    while not state.done:
        action = planner.act(state.copy())
        if action is None:
            print("the planner found no legal action")
            break
        obj, prim = action
        result = world.step(state, obj, prim)
        symbol = OBJECT_SYMBOLS[obj] if obj < len(OBJECT_SYMBOLS) else "*"
        print(f"  move {state.steps:2d}: {problem.names[obj]} ({symbol}) {Primitive(prim).name.lower():5s}"
              f" {result.path_length:3d} cells  reward {result.reward:+d}")
    print(side_by_side(before, grid_text(world, state), ("before (capitals: objects, lower case: targets, #: walls)", "after")))
    outcome = "solved" if state.success else "not solved"
    print(f"{outcome} in {state.steps} moves (lower bound {lb}), reward {state.total_reward}, path length {state.path_length} cells")
    return 0 if state.success else 1
