"""``npmo generate``: seeded instances like the published test sets, written to a file."""

from __future__ import annotations

import argparse

from npmo.policies.generator import generate_problems
from npmo.policies.instance_files import write_instances
from npmo.policies.instance_stats import format_summary, summarize

from npmo.quoting import shown

from ._common import UsageError, positive_int, refuse_existing, seed


def register(sub) -> None:
    p = sub.add_parser("generate", help="generate seeded instances like the published ones",
                       description="Generate instances like the published SceneMover test sets and print their statistics.")
    p.add_argument("--objects", type=positive_int, required=True, help="objects per instance")
    p.add_argument("--count", type=positive_int, default=20, help="instances (default 20)")
    p.add_argument("--seed", type=seed, default=0, help="seed (default 0)")
    p.add_argument("-o", "--output", required=True, help="file to write (.pkl SceneMover or .yaml scenario); never overwritten")
    p.add_argument("--no-stats", action="store_true", help="skip the statistics table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.policies.instance_files import instance_format
    from npmo.policies.scenemover_io import SLOTS

    refuse_existing(args.output)
    if instance_format(args.output) == "scenemover" and args.objects > SLOTS:  # known before generating
        raise UsageError(f"{shown(args.output)}: the SceneMover format holds at most {SLOTS} objects; write a .yaml "
                         f"scenario for {args.objects}")
    problems = generate_problems(args.objects, args.count, args.seed)
    write_instances(args.output, problems)
    print(f"wrote {len(problems)} instances of {args.objects} objects (seed {args.seed}) to {args.output}")
    if not args.no_stats:
        print(format_summary(summarize(problems)))
    return 0
