"""``npmo bench engine``: episodes per second in this process and on 1, 2, ... workers (registered by ``bench``)."""

from __future__ import annotations

import argparse
import os

from ._common import UsageError, positive_int, progress_bar, refuse_existing, write_json


def register(what) -> None:
    from npmo.parallel import ENGINES
    from npmo.policies.ablation import ROWS

    p = what.add_parser("engine", help="how the benchmark engine scales: episodes per second on 1, 2, ... workers",
                        description="The same planner episodes (a simulation budget, no clock: the same work anywhere) in "
                                    "this process and on each worker count; episodes per second, the speed-up over one "
                                    "worker, and a check that every configuration gave the same records.")
    p.add_argument("--workers", type=positive_int, nargs="+", default=[1, 2], help="worker counts (default 1 2)")
    p.add_argument("--engine", choices=ENGINES, default="ray", help="engine (default ray)")
    p.add_argument("--ray-address", metavar="HOST:PORT", help="a Ray cluster's head instead of a local instance")
    p.add_argument("--row", choices=list(ROWS), default="greedy-k",
                   help="the ablation row whose episodes run (default greedy-k: episodes of even length, so that the "
                        "last one's tail does not decide the figure; a search row's failures are 50 times its successes)")
    p.add_argument("--objects", type=positive_int, default=10, help="objects per instance (default 10)")
    p.add_argument("--episodes", type=positive_int, default=400, help="episodes per configuration (default 400)")
    p.add_argument("--budget-nodes", type=positive_int, default=100, help="simulations per decision of a search row (default 100)")
    p.add_argument("--json", metavar="OUT", help="the table as JSON (never overwritten)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.parallel import Engine, EngineError, check_address
    from npmo.policies.engine_bench import format_engine_bench, run_engine_bench

    refuse_existing(args.json)
    try:
        if args.ray_address:
            check_address(args.ray_address)
        engines = [Engine(args.engine, 1)] + [Engine(args.engine, w, args.ray_address, pool=True) for w in args.workers]
    except EngineError as exc:
        raise UsageError(str(exc)) from None
    with progress_bar(len(engines) * args.episodes, "bench engine") as bar:
        def progress(label: str, finished: int) -> None:
            bar.set_postfix_str(label)
            bar.update(1)

        result = run_engine_bench(engines, args.objects, args.episodes, args.budget_nodes, args.row, progress=progress)
    result["load_average"] = list(os.getloadavg())
    print(format_engine_bench(result))
    if args.json:
        write_json(args.json, result, indent=1)
        print(f"json: {args.json}")
    return 0 if all(r["same_results"] for r in result["rows"]) else 1
