"""``npmo bench faults``: injected faults in the simulated workcell and how each session ended (registered by ``bench``)."""

from __future__ import annotations

import argparse

from ._common import UsageError, add_set_option, positive_int, progress_bar, refuse_existing, seed, write_json


def register(what) -> None:
    from npmo.runtime.fault_injection import FAULT_KINDS

    p = what.add_parser("faults", help="injected faults (camera, arm, planner): recovered, stopped safely, wrong results",
                        description="Each fault case (a camera dropout, a frozen frame, NaN depth, a frame of the wrong "
                                    "size, a controller fault mid-push, an object slipping from under the pad, a planner "
                                    "that raises or overruns; once, and where it can persist, persisting) on generated "
                                    "scenes in the simulated workcell, each recorded and the recording verified. Wrong "
                                    "results (DONE that MuJoCo's ground truth contradicts) must be 0.")
    p.add_argument("--scenes", type=positive_int, default=3, help="scenes per fault case (default 3)")
    p.add_argument("--objects", type=positive_int, default=5, help="objects per scene (default 5)")
    p.add_argument("--first-seed", type=seed, default=1, help="first scene seed (default 1)")
    p.add_argument("--kinds", nargs="+", choices=FAULT_KINDS, default=list(FAULT_KINDS), help="fault kinds (default all)")
    p.add_argument("--config", metavar="FILE", help="runtime config (default: the repository's configs/sim.yaml)")
    add_set_option(p)
    p.add_argument("--json", metavar="OUT", help="the table and per-session rows as JSON (never overwritten)")
    p.set_defaults(func=run, realtime=False, planner=None, budget_seconds=None)


def run(args: argparse.Namespace) -> int:
    from npmo.runtime.fault_bench import CASES, format_fault_bench, run_fault_bench

    from .sim import load_runtime_config

    refuse_existing(args.json)
    config = load_runtime_config(args)
    cases = sum(kind in args.kinds for kind, _, _ in CASES)
    with progress_bar(cases * args.scenes, "bench faults") as bar:
        def progress(row) -> None:
            bar.set_postfix_str(f"{row['case']} seed {row['seed']}: {row['verdict']}")
            bar.update(1)

        result = run_fault_bench(args.scenes, args.objects, config, args.first_seed, tuple(args.kinds), progress)
    print(format_fault_bench(result))
    if args.json:
        write_json(args.json, result, indent=1)
    return 1 if result["wrong_results"] or result["unsafe_stops"] else 0
