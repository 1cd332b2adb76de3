"""``npmo bench ablation``: the paper's Table II rows with our implementations, beside the paper's."""

from __future__ import annotations

import argparse
import os

from ._common import UsageError, budget_seconds, positive_int, progress_bar, refuse_existing, seed, write_json


def register(what) -> None:
    from npmo.policies.ablation import ROWS

    p = what.add_parser("ablation", help="the paper's Table II rows (PPO, IL, PPO+IL, MCTS+...) and the baselines",
                        description="Every row on the same generated test sets (seeds never used in training); "
                                    "prints the table beside the paper's numbers and plots it.")
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS), metavar="ROW",
                   help=f"rows to run (default all: {', '.join(ROWS)})")
    p.add_argument("--objects", nargs="+", type=positive_int, default=[5, 10, 15, 20], help="object counts (default 5 10 15 20)")
    p.add_argument("--instances", type=positive_int, default=20, help="instances per object count (default 20)")
    p.add_argument("--seed", type=seed, default=2026, help="test-set seed (default 2026, reserved for evaluation)")
    p.add_argument("--budget-seconds", type=budget_seconds, default=1.0,
                   help="look-ahead limit per decision of the search rows (default 1.0)")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="processes running episodes side by side (default 1; decision times are per process)")
    p.add_argument("--json", metavar="OUT", required=True, help="tables and per-episode records (never overwritten)")
    p.add_argument("--plot", metavar="OUT.png", help="plot of SR per size and row beside the paper")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.policies.ablation import format_ablation, plot_ablation, run_ablation
    from npmo.policies.planners import Budget

    refuse_existing(args.json)
    refuse_existing(args.plot, "plot file")
    total = len(args.rows) * len(args.objects) * args.instances
    with progress_bar(total, "ablation") as bar:
        def progress(label, record) -> None:
            bar.set_postfix_str(f"{label} {record.objects} obj {'solved' if record.solved else 'failed'}")
            bar.update(1)

        result = run_ablation(args.rows, tuple(args.objects), args.instances, args.seed, Budget(seconds=args.budget_seconds),
                              workers=args.workers, progress=progress)
    result["load_average"] = list(os.getloadavg())
    print(format_ablation(result))
    write_json(args.json, result, indent=1)
    if args.plot:
        plot_ablation(result, args.plot)
        print(f"plot: {args.plot}")
    print(f"json: {args.json}")
    return 0
