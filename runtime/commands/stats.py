"""``npmo stats``: statistics of instance files beside the published test sets'."""

from __future__ import annotations

import argparse

from npmo.policies.instance_files import read_instances
from npmo.policies.instance_stats import format_summary, summarize


def register(sub) -> None:
    p = sub.add_parser("stats", help="statistics of instance files (areas, walls, blocking pairs, LB, infeasible)",
                       description="Print statistics of instance files beside the published figures.")
    p.add_argument("files", nargs="+", metavar="FILE", help="instance files (.pkl or .yaml)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    problems = [p for f in args.files for p in read_instances(f)]
    print(format_summary(summarize(problems)))
    return 0
