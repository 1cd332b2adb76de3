"""``npmo bench perception``: perception accuracy and latency on rendered noisy depth (registered by ``bench``)."""

from __future__ import annotations

import argparse

from ._common import UsageError, positive_int, progress_bar, refuse_existing, write_json


def register(what) -> None:
    p = what.add_parser("perception", help="perception on rendered noisy depth: poses, identities, IoU, latency",
                        description="Generated layouts of 5-20 objects in the MuJoCo workcell, noisy depth from home; "
                                    "perception scored against the simulation's ground truth, with a noise sweep.")
    p.add_argument("--layouts", type=positive_int, default=50, help="generated layouts (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of layouts and noise (default 0)")
    p.add_argument("--json", metavar="OUT", required=True, help="figures and per-layout results as JSON (never overwritten)")
    p.add_argument("--plot", metavar="OUT.png", help="plot of accuracy against noise (never overwritten)")
    p.add_argument("--no-sweep", action="store_true", help="skip the noise sweep")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.runtime.perception_bench import format_perception_bench, plot_noise_sweep, run_perception_bench

    refuse_existing(args.json)
    refuse_existing(args.plot)
    if args.plot and args.no_sweep:
        raise UsageError("--plot needs the noise sweep; drop --no-sweep")
    if args.plot and not args.plot.lower().endswith(".png"):
        raise UsageError(f"--plot {args.plot}: expected a .png file")
    with progress_bar(args.layouts, "bench perception") as bar:
        def progress(row) -> None:
            bar.set_postfix_str(f"{row['objects']} obj exact {row['pose_exact']}/{row['objects']} {row['latency_ms']:.0f} ms")
            bar.update(1)

        result = run_perception_bench(args.layouts, args.seed, sweep=not args.no_sweep, progress=progress)
    print(format_perception_bench(result))
    write_json(args.json, result, indent=1)
    if args.plot:
        plot_noise_sweep(result, args.plot)
        print(f"plot: {args.plot}")
    print(f"json: {args.json}")
    return 0
