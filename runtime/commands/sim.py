"""``npmo sim``: a dry run of the whole cycle in the MuJoCo workcell, optionally recorded to rerun.

The scenario's initial layout stands on the simulated table; the arm looks, plans, pushes and
looks again until every object is within the tolerance of its target (``perception.target_tolerance_mm``
and ``_deg``, on its continuous pose) or something needs a person. One status line per cycle, a
summary table at the end with every object's final error, as perceived and as MuJoCo has it; the
exit code is 0 only when the simulation's ground truth has every object within the tolerance of
its target. Ctrl-C stops the arm, closes the recording and exits 130.
"""

from __future__ import annotations

import argparse
import sys

from npmo.policies.warm_up import compile_kernels, notify_stderr

from ._common import UsageError, add_set_option, budget_seconds, check_live_viewer, positive_int, refuse_existing, seed, with_flags, write_json
from ._common import load_runtime_config as load_config_file


def register(sub) -> None:
    from npmo.policies.planners import PLANNERS

    p = sub.add_parser("sim", help="dry run in MuJoCo: perceive, plan, push, verify until done (optionally recorded)",
                       description="Run the perceive-plan-execute cycle in the simulated workcell on a scenario file's "
                                   "or a generated layout, with the settings of a runtime config (configs/sim.yaml).")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", metavar="FILE", help="scenario or instance file (.yaml or .pkl)")
    src.add_argument("--objects", type=positive_int, default=10, help="generate a scene with this many objects (default 10)")
    p.add_argument("--index", type=int, default=0, help="instance within --scenario (default 0)")
    p.add_argument("--seed", type=seed, default=1, help="generator seed with --objects (default 1)")
    p.add_argument("--config", metavar="FILE", help="runtime config (default: the repository's configs/sim.yaml)")
    add_set_option(p)
    p.add_argument("--planner", choices=sorted(PLANNERS), help="planner (default: the config's)")
    p.add_argument("--budget-seconds", type=budget_seconds, help="planner time per decision (default: the config's)")
    p.add_argument("--record", metavar="FILE.rrd", help="record the session to this rerun file (never overwritten)")
    p.add_argument("--record-frames", metavar="DIR.frames",
                   help="record every depth frame the cycle reads to this new frame recording (16-bit PNGs + JSON; "
                        "never overwritten; play back with RecordedDepthCamera)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    p.add_argument("--viewer", action="store_true",
                   help="watch the session live in rerun's native viewer while --record's file is written (needs a display)")
    p.add_argument("--json", metavar="OUT", help="write the session (cycles, transitions, outcome, timings) as JSON")
    p.add_argument("--quiet", action="store_true", help="no status line per cycle")
    p.set_defaults(func=run)


def load_runtime_config(args: argparse.Namespace):
    from npmo.runtime.config import DEFAULT_CONFIG_PATH

    config = load_config_file(args.config or DEFAULT_CONFIG_PATH, args.set)
    if config.backend != "sim":
        raise UsageError(f"{config.source}: backend: {config.backend!r} is a real workcell; a dry run needs a "
                         "backend: sim config (configs/sim.yaml), and the workcell is run with npmo run")
    flags: dict = {"planner.name": args.planner} if args.planner else {}
    if args.budget_seconds is not None:
        flags["planner.budget_seconds"] = args.budget_seconds
    if args.realtime:
        flags["sim.realtime"] = True
    return with_flags(config, flags)


def load_scenario(args: argparse.Namespace):
    from npmo.policies.generator import generate_problems
    from npmo.policies.instance_files import read_instances

    if args.scenario:
        problems = read_instances(args.scenario)
        if not 0 <= args.index < len(problems):
            raise UsageError(f"{args.scenario}: no instance {args.index} (the file holds {len(problems)})")
        return problems[args.index], f"{args.scenario} instance {args.index}"
    return generate_problems(args.objects, 1, args.seed)[0], f"generated, {args.objects} objects, seed {args.seed}"


def run(args: argparse.Namespace) -> int:
    from npmo.drivers.frame_file import FrameFileError
    from npmo.runtime.sim_session import run_sim_session

    if args.record and not args.record.endswith(".rrd"):
        raise UsageError(f"{args.record}: a recording must be a .rrd file")
    refuse_existing(args.record, "recording")
    if args.viewer:
        check_live_viewer(args.record)
    if args.record_frames and not args.record_frames.rstrip("/").endswith(".frames"):
        raise UsageError(f"{args.record_frames}: a frame recording must be a NAME.frames directory")
    refuse_existing(args.record_frames, "frame recording")
    refuse_existing(args.json)
    config = load_runtime_config(args)
    problem, origin = load_scenario(args)
    check_scenario_cells(config, problem, origin)
    print(f"npmo sim: {origin}; {problem.num_objects} objects, {len(problem.walls)} wall cells; planner {config.planner.name} "
          f"({config.planner.budget_seconds or 'default'} s per decision); config {config.source}", flush=True)
    status = None if args.quiet else (lambda line: print(line, flush=True))
    compile_kernels(notify_stderr)  # said when slow (a first run); then no decision pays for it
    try:
        result = run_sim_session(problem, config, record=args.record, status=status, seed=args.seed,
                                 session_info={"scenario": origin}, record_frames=args.record_frames,
                                 live_viewer=args.viewer)
    except KeyboardInterrupt:
        print("npmo sim: interrupted: the arm was stopped" + (f"; recording closed: {args.record}" if args.record else "")
              + (f"; depth frames kept: {args.record_frames}" if args.record_frames else ""), file=sys.stderr)
        return 130
    except FrameFileError as exc:  # the frame recording could not be created (a missing folder, no permission)
        raise UsageError(str(exc)) from None
    print(format_summary(result))
    if args.record:
        print(f"recording: {args.record} (npmo replay {args.record} --summary)")
    if args.record_frames:
        print(f"depth frames: {args.record_frames}")
    if args.json:
        write_json(args.json, result.to_json())
    return 0 if result.within_tolerance else 1


def check_scenario_cells(config, problem, origin: str) -> None:
    """The target tolerance below half the scenario's cell, or a UsageError naming the key."""
    from npmo.runtime.config import tolerance_problems

    problems = tolerance_problems(config, problem.cell_size, config.source, f" of {origin}")
    if problems:
        raise UsageError(problems[0])


def format_summary(result) -> str:
    import numpy as np

    s = result.session
    stages = s.stage_seconds()
    cells = "every object at its target cell" if result.at_target else "not at target: " + ", ".join(result.off_target)
    within = ("every object within the tolerance of its target" if result.within_tolerance
              else "not within tolerance: " + "; ".join(result.not_within()))
    lines = [
        f"outcome: {s.outcome.value}: {s.reason}",
        f"ground truth: {within}; to the cell: {cells}",
        f"pushes {s.pushes}, cycles {len(s.cycles)}, mismatches {s.mismatches}, recoveries {s.recoveries}; "
        f"wall {s.wall_seconds:.1f} s, simulated {result.sim_seconds:.1f} s, build {result.build_seconds:.1f} s",
        f"{'stage':10s} {'median':>9s} {'max':>9s} {'total':>9s}",
    ]
    for name in ("perceive", "plan", "execute", "record"):
        v = stages.get(name)
        if v:
            lines.append(f"{name:10s} {np.median(v):8.3f}s {np.max(v):8.3f}s {np.sum(v):8.2f}s")
    return "\n".join(lines + final_error_table(result))


def final_error_table(result) -> list[str]:
    """Each object's final error from its target: as last perceived (``-``: no sub-cell pose) and
    as MuJoCo has it; ``OFF``: not within the tolerance in truth."""
    final, truth = result.session.final, result.truth
    seen = {e.name: e for e in final.errors} if final else {}
    true = {e.name: e for e in truth.errors} if truth else {}
    tolerance = truth.tolerance if truth else final.tolerance if final else None
    if tolerance is None:
        return []
    off = set(result.off_table) | {e.name for e in true.values() if not e.within(tolerance)}

    def error(e) -> str:
        if e is None or e.position_m is None or e.yaw_deg is None:
            return f"{'-':>7s} {'-':>7s}"
        return f"{e.position_m * 1e3:7.2f} {e.yaw_deg:7.2f}"

    names = list(true or seen)
    width = max(6, *(len(n) for n in names))
    lines = [f"final error from the target ({tolerance.text()})",
             f"  {'object':{width}s} {'seen mm':>7s} {'deg':>7s} {'true mm':>7s} {'deg':>7s}"]
    for name in names:
        lines.append(f"  {name:{width}s} {error(seen.get(name))} {error(true.get(name))}" + ("  OFF" if name in off else ""))
    return lines
