"""``npmo bench <what>``: the benchmarks (grid-world speed, planners)."""

from __future__ import annotations

import argparse
import importlib
import os

from ._common import (UsageError, add_engine_options, add_planner_options, engine_from, open_journal, planner_factory, positive_int,
                      progress_bar, refuse_existing, report_shard, seed, write_json)

# Further benchmarks, one module each under runtime/commands/, each exposing ``register(what)``
# which adds its parser to the ``bench`` subparsers.
BENCH_MODULES: tuple[str, ...] = (
    "bench_ablation",
    "bench_calibration",
    "bench_engine",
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
    add_engine_options(pl)
    pl.add_argument("--json", metavar="OUT", required=True,
                    help="per-instance results and summary as JSON (never overwritten); episodes stream to "
                         "OUT.episodes.jsonl as they finish (with --shard only that journal is written)")
    pl.add_argument("--plot", metavar="OUT.png", help="plot SR and steps per object count beside the paper")
    pl.set_defaults(func=run_planner)

    mg = what.add_parser("merge", help="the result of a sharded benchmark, from its shards' journals",
                         description="Merge the journals (OUT.episodes.jsonl) that the shards of one `npmo bench planner` "
                                     "or `npmo bench ablation` run wrote (--shard I/N) into the JSON, table and plot an "
                                     "unsharded run gives. Refused unless every journal belongs to the same run and "
                                     "together they hold every episode.")
    mg.add_argument("journals", nargs="+", metavar="JOURNAL", help="the shards' .episodes.jsonl files")
    mg.add_argument("--json", metavar="OUT", required=True, help="the merged result (never overwritten)")
    mg.add_argument("--plot", metavar="OUT.png", help="its plot")
    mg.set_defaults(func=run_merge)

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
    from npmo.policies.planners import Budget

    refuse_existing(args.json)
    refuse_existing(args.plot)
    planner_factory(args)  # an unknown planner or missing weights: refused before any work
    engine = engine_from(args)
    instances = [(f, i, p) for f in args.instances for i, p in enumerate(read_instances(f))]
    options = {"k": args.k} if args.planner == "greedy-k" else {}
    run = benchmark.identity(args.planner, options, Budget(seconds=args.budget_seconds), args.instances, len(instances), args.seed)
    journal, shard = open_journal(args, run)
    with journal:
        with progress_bar(-(-len(instances) // shard.count), f"bench {args.planner}") as bar:
            bar.update(len(journal.done))

            def progress(record) -> None:
                bar.set_postfix_str(f"{record.objects} obj {'solved' if record.solved else ('infeasible' if not record.feasible else 'failed')}")
                bar.update(1)

            done = benchmark.run_benchmark(run, instances, engine, journal, shard, progress=progress)
    if shard.count > 1:
        return report_shard(journal, shard, done)
    meta = {"files": args.instances, "k": args.k, "budget_seconds": args.budget_seconds, "engine": engine.describe(),
            "resumed": args.resume, "journal": journal.path, "load_average": list(os.getloadavg())}
    _report_planner(benchmark.assemble(run, done, meta), args.json, args.plot)
    return 0


def _report_planner(result: dict, json_path: str, plot: str | None) -> None:
    from npmo.policies import benchmark

    print(benchmark.format_table(result["summary"], result["planner"]))
    infeasible = [r for r in result["instances"] if not r["feasible"]]
    if infeasible:
        print("proven infeasible (not pushed on): " + "; ".join(
            f"{os.path.basename(r['file'])}#{r['index']} objects {r['infeasible_objects']}" for r in infeasible))
    write_json(json_path, result, indent=1)
    if plot:
        benchmark.plot(result["summary"], result["planner"], plot)
        print(f"plot: {plot}")
    print(f"json: {json_path}")


def run_merge(args: argparse.Namespace) -> int:
    from npmo import journal

    refuse_existing(args.json)
    refuse_existing(args.plot, "plot file")
    run, done = journal.merge(args.journals)
    meta = {"merged_from": args.journals, "load_average": list(os.getloadavg())}
    if run.get("benchmark") == "planner":
        from npmo.policies import benchmark

        _report_planner(benchmark.assemble(run, done, meta), args.json, args.plot)
    elif run.get("benchmark") == "ablation":
        from npmo.policies.ablation import assemble

        from .bench_ablation import report

        report({**assemble(run, done), **meta}, args.json, args.plot)
    else:
        raise UsageError(f"{args.journals[0]}: a journal of {str(run.get('benchmark'))[:40]!r}, which npmo bench merge does not know")
    return 0
