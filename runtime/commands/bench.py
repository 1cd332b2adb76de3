"""``npmo bench <what>``: the benchmarks (grid-world speed, planners)."""

from __future__ import annotations

import argparse
import importlib
import os

from ._common import UsageError, add_planner_options, planner_factory, positive_int, progress_bar, refuse_existing, seed, write_json

# Further benchmarks, one module each under runtime/commands/, each exposing ``register(what)``
# which adds its parser to the ``bench`` subparsers.
BENCH_MODULES: tuple[str, ...] = (
    "bench_ablation",
    "bench_calibration",
    "bench_faults",
    "bench_fuzz",
    "bench_loop",
    "bench_perception",
    "bench_soak",
)


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks: grid-world speed, planners",
                       description="Benchmarks. Timings belong here, not in tests.")
    what = p.add_subparsers(dest="what", metavar="WHAT")
    what.required = True

    g = what.add_parser("grid", help="grid-world speed on generated instances",
                        description="Legality mask, one slide, one A* and a state copy, medians along random rollouts.")
    g.add_argument("--objects", type=positive_int, default=20, help="objects per instance (default 20)")
    g.add_argument("--instances", type=positive_int, default=20, help="generated instances (default 20)")
    g.add_argument("--states", type=positive_int, default=5, help="states per instance along a random rollout (default 5)")
    g.add_argument("--seed", type=seed, default=0, help="seed (default 0)")
    g.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    g.set_defaults(func=run_grid)

    sm = what.add_parser("sim", help="the MuJoCo workcell: physics rate, depth fps, build time, tracking",
                         description="Physics real-time factor, depth render rate, scene build time and path tracking.")
    sm.add_argument("--objects", type=positive_int, default=20, help="objects in the scene (default 20)")
    sm.add_argument("--seed", type=seed, default=0, help="seed of the generated layout (default 0)")
    sm.add_argument("--json", metavar="OUT", help="write the figures as JSON (never overwritten)")
    sm.set_defaults(func=run_sim)

    pl = what.add_parser("planner", help="a planner on instance files, as the paper's Table II",
                         description="Run a planner on every instance; print Table II figures, LB gap and decision times.")
    add_planner_options(pl)
    pl.add_argument("--instances", nargs="+", required=True, metavar="FILE", help="instance files (.pkl or .yaml)")
    pl.add_argument("--seed", type=seed, default=0, help="planner seed (default 0)")
    pl.add_argument("--json", metavar="OUT", required=True, help="per-instance results and summary as JSON (never overwritten)")
    pl.add_argument("--plot", metavar="OUT.png", help="plot SR and steps per object count beside the paper")
    pl.set_defaults(func=run_planner)

    for name in BENCH_MODULES:
        importlib.import_module(f"npmo.runtime.commands.{name}").register(what)


def run_grid(args: argparse.Namespace) -> int:
    from npmo.policies.grid_bench import format_grid_bench, run_grid_bench

    refuse_existing(args.json)
    with progress_bar(args.instances, "grid bench") as bar:
        result = run_grid_bench(args.objects, args.instances, args.states, args.seed, progress=lambda k: bar.update(1))
    print(format_grid_bench(result))
    if args.json:
        write_json(args.json, result, indent=2)
    return 0


def run_sim(args: argparse.Namespace) -> int:
    from npmo.sim_backend.sim_bench import format_sim_bench, run_sim_bench

    refuse_existing(args.json)
    print("npmo bench sim: building the scene and measuring (about half a minute) ...", flush=True)
    result = run_sim_bench(args.objects, args.seed)
    print(format_sim_bench(result))
    if args.json:
        write_json(args.json, result, indent=2)
    return 0


def run_planner(args: argparse.Namespace) -> int:
    from npmo.policies import benchmark
    from npmo.policies.instance_files import read_instances

    refuse_existing(args.json)
    refuse_existing(args.plot)
    make = planner_factory(args)
    instances = [(f, i, p) for f in args.instances for i, p in enumerate(read_instances(f))]
    with progress_bar(len(instances), f"bench {args.planner}") as bar:
        def progress(record) -> None:
            bar.set_postfix_str(f"{record.objects} obj {'solved' if record.solved else ('infeasible' if not record.feasible else 'failed')}")
            bar.update(1)

        records = benchmark.run_benchmark(instances, make, seed=args.seed, progress=progress)
    summary = benchmark.summarize(records)
    print(benchmark.format_table(summary, args.planner))
    infeasible = [r for r in records if not r.feasible]
    if infeasible:
        print("proven infeasible (not pushed on): " + "; ".join(
            f"{os.path.basename(r.file)}#{r.index} objects {r.infeasible_objects}" for r in infeasible))
    meta = {"files": args.instances, "k": args.k, "budget_seconds": args.budget_seconds, "load_average": list(os.getloadavg())}
    write_json(args.json, benchmark.to_json(records, summary, args.planner, args.seed, meta), indent=1)
    if args.plot:
        benchmark.plot(summary, args.planner, args.plot)
        print(f"plot: {args.plot}")
    print(f"json: {args.json}")
    return 0
