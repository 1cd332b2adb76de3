"""``npmo bench ablation``: the paper's Table II rows with our implementations, beside the paper's."""

from __future__ import annotations

import argparse
import os

from ._common import (MAX_BUDGET_SECONDS, UsageError, add_engine_options, budget_seconds, engine_from, open_journal,
                      positive_int, progress_bar, refuse_existing, report_shard, seed, write_json)


def register(what) -> None:
    from npmo.policies.ablation import ROWS

    p = what.add_parser("ablation", help="the paper's Table II rows (PPO, DQN, IL, PPO+IL, MCTS+...) and the baselines",
                        description="Every row on the same generated test sets (seeds never used in training); "
                                    "prints the table beside the paper's numbers and plots it.")
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS), metavar="ROW",
                   help=f"rows to run (default all: {', '.join(ROWS)})")
    p.add_argument("--objects", nargs="+", type=positive_int, default=[5, 10, 15, 20], help="object counts (default 5 10 15 20)")
    p.add_argument("--instances", type=positive_int, default=20, help="instances per object count (default 20)")
    p.add_argument("--seed", type=seed, default=2026, help="test-set seed (default 2026, reserved for evaluation)")
    p.add_argument("--budget-seconds", type=budget_seconds, default=None,
                   help="look-ahead limit per decision of the search rows (default 1.0, or none where --budget-nodes "
                        "is given)")
    p.add_argument("--budget-nodes", type=positive_int, default=None,
                   help="stop each decision of the search rows after this many simulations: alone, a budget that "
                        "gives the same results on any machine, whatever its speed or load")
    p.add_argument("--weights", metavar="CKPT",
                   help="a policy-value checkpoint that replaces the shipped network of every policy-network row (PPO, "
                        "IL, PPO+IL, MCTS+PPO, MCTS+PPO+IL): trained weights against the same test sets")
    p.add_argument("--dqn-weights", metavar="CKPT",
                   help="a Q-network checkpoint (npmo train dqn) that replaces the shipped one of the DQN rows (DQN, "
                        "MCTS+DQN)")
    add_engine_options(p)
    p.add_argument("--json", metavar="OUT", required=True,
                   help="tables and per-episode records (never overwritten); episodes stream to OUT.episodes.jsonl "
                        "as they finish (with --shard only that journal is written)")
    p.add_argument("--plot", metavar="OUT.png", help="plot of SR per size and row beside the paper")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.policies.ablation import assemble, identity, run_ablation
    from npmo.policies.planners import Budget

    refuse_existing(args.json)
    refuse_existing(args.plot, "plot file")
    engine = engine_from(args)
    # --budget-nodes alone: the clock's limit is the longest budget a decision may have, so that simulations decide
    seconds = args.budget_seconds if args.budget_seconds is not None else (MAX_BUDGET_SECONDS if args.budget_nodes else 1.0)
    budget = Budget(seconds=seconds, nodes=args.budget_nodes)
    _check_weights(args.weights, args.dqn_weights)
    run_id = identity(args.rows, tuple(args.objects), args.instances, args.seed, budget, weights=args.weights,
                      dqn_weights=args.dqn_weights)
    journal, shard = open_journal(args, run_id)
    with journal:
        total = -(-len(args.rows) * len(args.objects) * args.instances // shard.count)
        with progress_bar(total, "ablation" if shard.count == 1 else f"ablation shard {shard}") as bar:
            bar.update(len(journal.done))

            def progress(label, record) -> None:
                bar.set_postfix_str(f"{label} {record.objects} obj {'solved' if record.solved else 'failed'}")
                bar.update(1)

            done = run_ablation(args.rows, tuple(args.objects), args.instances, args.seed, budget, engine=engine,
                                journal=journal, shard=shard, progress=progress, weights=args.weights,
                                dqn_weights=args.dqn_weights)
    if shard.count > 1:
        return report_shard(journal, shard, done)
    result = assemble(run_id, done)
    result["engine"] = engine.describe()
    result["resumed"] = args.resume
    result["journal"] = journal.path
    result["load_average"] = list(os.getloadavg())
    report(result, args.json, args.plot)
    return 0


def _check_weights(weights: str | None, dqn_weights: str | None) -> None:
    """Each option's checkpoint exists and holds its kind of network: a policy's logits are no
    Q-values (nor the reverse), so the other kind is refused in one line, naming the right option."""
    from npmo.policies.network import POLICY_VALUE, Q_VALUES, load_checkpoint

    for option, path, kind, other in (("--weights", weights, POLICY_VALUE, "--dqn-weights"),
                                      ("--dqn-weights", dqn_weights, Q_VALUES, "--weights")):
        if path is None:
            continue
        if not os.path.isfile(path):
            raise UsageError(f"{option} {path}: no such file")
        try:
            load_checkpoint(path, kind=kind)
        except ValueError as exc:
            hint = f" (give it as {other})" if "checkpoint, not a" in str(exc) else ""
            raise UsageError(f"{option} {exc}{hint}") from None


def report(result: dict, json_path: str, plot: str | None) -> None:
    """The table printed, the JSON and the plot written (also for ``npmo bench merge``)."""
    from npmo.policies.ablation import format_ablation, plot_ablation

    print(format_ablation(result))
    write_json(json_path, result, indent=1)
    if plot:
        plot_ablation(result, plot)
        print(f"plot: {plot}")
    print(f"json: {json_path}")
