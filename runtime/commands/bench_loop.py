"""``npmo bench loop``: closed-loop success in MuJoCo against the planner in the grid world (registered by ``bench``)."""

from __future__ import annotations

import argparse
import os

from npmo.atomic import save_new_figure

from ._common import (UsageError, add_engine_options, add_set_option, budget_seconds, engine_from, open_journal,
                      positive_int, progress_bar, refuse_existing, seed, write_json)


def register(what) -> None:
    from npmo.policies.planners import PLANNERS

    p = what.add_parser("loop", help="the closed cycle in MuJoCo on generated scenes: success, pushes over plan, stage times",
                        description="Each generated scene runs open loop in the grid world and closed loop in the simulated "
                                    "workcell (recorded); success is MuJoCo's ground truth with every object within the "
                                    "target tolerance (perception.target_tolerance_mm, _deg) of its target; wrong_done "
                                    "counts scenes declared solved that the ground truth contradicts.")
    p.add_argument("--objects", type=positive_int, nargs="+", default=[5, 10], help="object counts (default 5 10)")
    p.add_argument("--seeds", type=positive_int, default=20, help="scenes per object count (default 20)")
    p.add_argument("--first-seed", type=seed, default=1, help="first scene seed (default 1)")
    p.add_argument("--config", metavar="FILE", help="runtime config (default: the repository's configs/sim.yaml)")
    add_set_option(p)
    p.add_argument("--planner", choices=sorted(PLANNERS), help="planner (default: the config's)")
    p.add_argument("--budget-seconds", type=budget_seconds, help="planner time per decision (default: the config's)")
    add_engine_options(p, shardable=False)  # whole: its failed scenes' recordings stay on one host
    p.add_argument("--json", metavar="OUT", required=True,
                   help="figures and per-scene results as JSON (never overwritten); each scene's row streams to "
                        "OUT.episodes.jsonl as it finishes (--resume continues an interrupted run from it)")
    p.add_argument("--keep-recordings", metavar="DIR",
                   help="where the failed scenes' rerun recordings are kept, to open in rerun (default: beside the "
                        "JSON, OUT minus .json plus -failed; a new or empty folder)")
    p.add_argument("--drop-recordings", action="store_true", help="keep no recordings of failed scenes")
    p.add_argument("--plot", metavar="OUT.png", help="success rate and pushes over plan per object count")
    p.set_defaults(func=run, realtime=False)


def run(args: argparse.Namespace) -> int:
    from npmo.runtime.loop_bench import format_loop_bench, identity, run_loop_bench

    from .sim import load_runtime_config

    refuse_existing(args.json)
    refuse_existing(args.plot)
    keep_dir = None if args.drop_recordings else args.keep_recordings or failed_recordings_dir(args.json)
    if (keep_dir is not None and os.path.exists(keep_dir) and (not os.path.isdir(keep_dir) or os.listdir(keep_dir))
            and not args.resume):  # a resumed run adds its failed scenes' recordings to the folder it began
        raise UsageError(f"--keep-recordings {keep_dir}: exists and is not an empty folder (nothing is overwritten)")
    if args.plot and not args.plot.lower().endswith(".png"):
        raise UsageError(f"--plot {args.plot}: expected a .png file")
    engine = engine_from(args)
    config = load_runtime_config(args)
    journal, _ = open_journal(args, identity(args.objects, args.seeds, config, args.first_seed))
    with journal, progress_bar(len(args.objects) * args.seeds, "bench loop") as bar:
        bar.update(len(journal.done))

        def progress(row) -> None:
            verdict = "ok" if row["success"] else "WRONG DONE" if row["wrong_done"] else row["failure_class"]
            bar.set_postfix_str(f"{row['objects']} obj seed {row['seed']}: {verdict} "
                                f"{row['pushes']} pushes (grid {row['grid_steps']})")
            bar.update(1)

        result = run_loop_bench(args.objects, args.seeds, config, args.first_seed, engine, progress, keep_dir, journal)
    print(format_loop_bench(result))
    write_json(args.json, result, indent=1)
    if args.plot:
        plot_loop_bench(result, args.plot)
        print(f"plot: {args.plot}")
    print(f"json: {args.json}")
    if keep_dir is not None and os.path.isdir(keep_dir):
        print(f"failed scenes' recordings: {keep_dir} (rerun FILE.rrd)")
    return 0


def failed_recordings_dir(json_path: str) -> str:
    stem = json_path[:-5] if json_path.lower().endswith(".json") else json_path
    return f"{stem}-failed"


def plot_loop_bench(r: dict, path: str) -> None:
    import matplotlib.pyplot as plt
    import numpy as np

    sizes = list(r["success_rate"])
    fig, (a, c, b) = plt.subplots(1, 3, figsize=(13, 3.8))
    rate = np.array([r["success_rate"][n] * 100 for n in sizes])
    lo = np.array([r["success_interval_95"][n][0] * 100 for n in sizes])
    hi = np.array([r["success_interval_95"][n][1] * 100 for n in sizes])
    a.bar([f"{n}" for n in sizes], rate, yerr=[rate - lo, hi - rate], capsize=4,
          label="MuJoCo closed loop (solved, ground truth within tolerance; Wilson 95 %)")
    a.plot([f"{n}" for n in sizes], [r["success_rate_cell"][n] * 100 for n in sizes], "bs:", label="to the cell")
    a.plot([f"{n}" for n in sizes], [r["grid_success_rate"][n] * 100 for n in sizes], "ko--", label="grid world")
    a.axhline(95, color="r", lw=0.8, label="goal 95 %")
    a.set(xlabel="objects", ylabel="scenes solved (%)", ylim=(0, 105))
    a.legend(fontsize=7)
    classes = sorted({k for n in sizes for k in r["failure_classes"][n]})
    bottom = np.zeros(len(sizes))
    for k in classes:
        counts = np.array([r["failure_classes"][n].get(k, 0) for n in sizes], dtype=float)
        c.bar([f"{n}" for n in sizes], counts, bottom=bottom, label=k)
        bottom += counts
    c.set(xlabel="objects", ylabel="failed scenes", title="failure classes")
    if classes:
        c.legend(fontsize=7)
    stages = [s for s, v in r["cycle_seconds"].items() if v["median"] is not None]
    b.bar(stages, [r["cycle_seconds"][s]["median"] for s in stages])
    b.set(ylabel="median seconds per cycle", title="per-cycle time")
    fig.tight_layout()
    save_new_figure(fig, path, dpi=120)
