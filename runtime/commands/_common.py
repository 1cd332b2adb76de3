"""Helpers shared by the subcommands: instance loading, planner options, progress bars."""

from __future__ import annotations

import argparse
import os
import sys

from npmo.policies.planners import PLANNERS, Budget, UnknownPlannerError, make_planner


class UsageError(Exception):
    """A mistake in what the user asked for; printed as one line, exit code 2."""


def refuse_existing(path: str | None, what: str = "output file") -> None:
    """Outputs are never overwritten: stop before any work if one exists."""
    if path and os.path.exists(path):
        raise UsageError(f"{path} exists; choose another {what} (nothing is overwritten)")


def write_json(path: str, data, indent: int = 1) -> None:
    """Write ``data`` as JSON to a new file (mode "x": an existing one is never overwritten)."""
    import json

    with open(path, "x") as f:
        json.dump(data, f, indent=indent)


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def add_planner_options(parser: argparse.ArgumentParser, default: str = "mcts") -> None:
    parser.add_argument("--planner", default=default, choices=sorted(PLANNERS), help=f"planner to use (default {default})")
    parser.add_argument("--k", type=positive_int, default=10, help="greedy-k: randomized greedy runs per plan (default 10)")
    parser.add_argument("--budget-seconds", type=float, default=None, help="look-ahead time limit per decision (default: the planner's own; the MCTS planners 1 s, 5x while no solution is known at the start of an episode)")


def planner_factory(args: argparse.Namespace):
    options = {"k": args.k} if args.planner == "greedy-k" else {}
    budget = Budget(seconds=args.budget_seconds)
    try:
        make_planner(args.planner, budget, **options)
    except UnknownPlannerError as exc:
        raise UsageError(str(exc)) from None
    return lambda: make_planner(args.planner, budget, **options)


def progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True, leave=True)
