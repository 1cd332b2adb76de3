"""``npmo bench perception``: perception accuracy and latency on rendered noisy frames (registered by ``bench``)."""

from __future__ import annotations

import argparse

from ._common import UsageError, positive_int, progress_bar, refuse_existing, seed, write_json


def register(what) -> None:
    p = what.add_parser("perception", help="perception on rendered noisy frames: poses, identities, IoU, latency",
                        description="Layouts of 5-20 objects in the MuJoCo workcell, perception scored against the "
                                    "simulation's ground truth, with a noise sweep. Suite standard: generated scenes "
                                    "on their grid poses, noisy depth from home. Suite hard: the generator's scenes, "
                                    "scenes after simulated pushes (off their cells, turned, pressed together and "
                                    "against walls) and thin bars beside walls, RGB-D from home plus the views from "
                                    "above perception asks for.")
    p.add_argument("--suite", choices=("standard", "hard"), default="standard", help="which layouts (default standard)")
    p.add_argument("--layouts", type=positive_int, default=50, help="layouts (default 50)")
    p.add_argument("--seed", type=seed, default=0, help="seed of layouts and noise (default 0)")
    p.add_argument("--json", metavar="OUT", required=True, help="figures and per-layout results as JSON (never overwritten)")
    p.add_argument("--plot", metavar="OUT.png", help="plot of accuracy against noise (never overwritten)")
    p.add_argument("--no-sweep", action="store_true", help="skip the noise sweep")
    p.add_argument("--table", choices=("laminate", "slick"), default="laminate",
                   help="the workcell's table and parts, as sim.table names them (default laminate: 5 mm ABS tiles "
                        "on a laminate worktop, 3 cm walls; slick: 15 mm parts, 5 cm walls)")
    p.add_argument("--depth-only", action="store_true", help="hard suite: frames without colour (the standard suite's never have it)")
    p.set_defaults(func=run)


def _postfix(row: dict) -> str:
    kind = f"{row['kind']} " if "kind" in row else ""
    views = f" {row['views']} views" if "kind" in row else ""
    return f"{kind}{row['objects']} obj exact {row['pose_exact']}/{row['objects']} found {row['found']}{views} {row['latency_ms']:.0f} ms"


def run(args: argparse.Namespace) -> int:
    from npmo.runtime.perception_bench import format_perception_bench, plot_noise_sweep, run_perception_bench

    refuse_existing(args.json)
    refuse_existing(args.plot)
    if args.plot and args.no_sweep:
        raise UsageError("--plot needs the noise sweep; drop --no-sweep")
    if args.plot and not args.plot.lower().endswith(".png"):
        raise UsageError(f"--plot {args.plot}: expected a .png file")
    if args.depth_only and args.suite != "hard":
        raise UsageError("--depth-only is for --suite hard (the standard suite is depth only)")
    with progress_bar(args.layouts, f"bench perception ({args.suite})") as bar:
        def progress(row) -> None:
            bar.set_postfix_str(_postfix(row))
            bar.update(1)

        result = run_perception_bench(args.layouts, args.seed, sweep=not args.no_sweep, progress=progress,
                                      suite=args.suite, color=not args.depth_only, table=args.table)
    print(format_perception_bench(result))
    write_json(args.json, result, indent=1)
    if args.plot:
        plot_noise_sweep(result, args.plot)
        print(f"plot: {args.plot}")
    print(f"json: {args.json}")
    return 0
