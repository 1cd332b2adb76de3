"""``npmo bench soak``: many dry runs in one process; memory, file descriptors, threads and recordings (registered by ``bench``)."""

from __future__ import annotations

import argparse

from ._common import UsageError, add_set_option, budget_seconds, positive_int, progress_bar, refuse_existing, seed, write_json


def register(what) -> None:
    from npmo.policies.planners import PLANNERS

    p = what.add_parser("soak", help="many dry runs in one process: resident memory, file descriptors, threads, recordings",
                        description="Runs simulated sessions of small generated scenes one after another in this "
                                    "process, each recorded and checked with rerun rrd verify, and reads the process's "
                                    "resident memory, open file descriptors and threads after each. Goal: under 5 % "
                                    "memory growth from session 10 to the last, no descriptor or thread left behind.")
    p.add_argument("--sessions", type=positive_int, default=100, help="sessions (default 100)")
    p.add_argument("--objects", type=positive_int, default=3, help="objects per scene (default 3)")
    p.add_argument("--first-seed", type=seed, default=1, help="first scene seed (default 1)")
    p.add_argument("--config", metavar="FILE", help="runtime config (default: the repository's configs/sim.yaml)")
    add_set_option(p)
    p.add_argument("--planner", choices=sorted(PLANNERS), help="planner (default: the config's)")
    p.add_argument("--budget-seconds", type=budget_seconds, help="planner time per decision (default: the config's)")
    p.add_argument("--json", metavar="OUT", help="figures and per-session rows as JSON (never overwritten)")
    p.add_argument("--plot", metavar="OUT.png", help="memory, descriptors and threads per session")
    p.add_argument("--keep-failed-recordings", metavar="DIR", help="keep recordings that fail verification here")
    p.add_argument("--strict", action="store_true", help="exit 1 when the soak misses a goal")
    p.set_defaults(func=run, realtime=False)


def run(args: argparse.Namespace) -> int:
    from npmo.runtime.soak_bench import format_soak, plot_soak, run_soak, soak_verdict

    from .sim import load_runtime_config

    refuse_existing(args.json)
    refuse_existing(args.plot)
    if args.plot and not args.plot.lower().endswith(".png"):
        raise UsageError(f"--plot {args.plot}: expected a .png file")
    config = load_runtime_config(args)
    with progress_bar(args.sessions, "bench soak") as bar:
        def progress(row) -> None:
            bar.set_postfix_str(f"session {row['session']}: {row['outcome']}, {row['rss_mb']:.0f} MiB, "
                                f"{row['open_fds']} fds")
            bar.update(1)

        result = run_soak(args.sessions, args.objects, config, args.first_seed, progress, args.keep_failed_recordings)
    print(format_soak(result))
    if args.json:
        write_json(args.json, result, indent=1)
    if args.plot:
        plot_soak(result, args.plot)
    return 1 if args.strict and soak_verdict(result) else 0
