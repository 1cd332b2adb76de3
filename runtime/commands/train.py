"""``npmo train {dataset,il,ppo,distill,dqn,export,convert}``: expert data, imitation, PPO, search
distillation, DQN (the Q-network of the paper's DQN rows), a weights-only copy, and the conversion
of npmo 0.1's pickle checkpoints to safetensors."""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from npmo.quoting import shown

from ._common import (UsageError, add_worker_options, engine_from, nonnegative_int, positive_float, positive_int, progress_bar,
                      refuse_existing, seed)


def _command_line() -> str:
    return "npmo " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def register(sub) -> None:
    p = sub.add_parser("train", help="train the networks: expert data, imitation, PPO, distillation, DQN",
                       description="Train the paper's policy-value network (expert data, imitation (IL), then PPO; "
                                   "search distillation) and the DQN rows' Q-network.")
    what = p.add_subparsers(dest="what", metavar="WHAT")
    what.required = True
    _register_dataset(what)
    _register_il(what)
    _register_ppo(what)
    _register_distill(what)
    _register_dqn(what)
    _register_export(what)


def _register_dataset(what) -> None:
    from npmo.policies.planners import DEFAULT_GREEDY_K, PLANNERS
    from npmo.policies.training.dataset import TRAINING_SEED_BASE

    d = what.add_parser("dataset", help="expert episodes of a planner on generated instances (SceneMover pickle)",
                        description="Run a planner on generated instances and keep its solved episodes as expert data.")
    d.add_argument("--planner", default="greedy-k", choices=sorted(PLANNERS), help="expert planner (default greedy-k)")
    d.add_argument("--k", type=positive_int, default=DEFAULT_GREEDY_K,
                   help=f"greedy-k: randomized greedy runs per plan (default {DEFAULT_GREEDY_K})")
    d.add_argument("--episodes", type=positive_int, default=300, help="solved episodes to collect (default 300)")
    d.add_argument("--objects", type=positive_int, nargs="+", default=[5, 10, 15, 20],
                   help="object counts, taken round-robin (default 5 10 15 20)")
    d.add_argument("--seed", type=seed, default=TRAINING_SEED_BASE,
                   help=f"instance seed; 2026 and 1000-1999 are reserved for evaluation (default {TRAINING_SEED_BASE})")
    add_worker_options(d)
    d.add_argument("--max-attempts", type=positive_int, default=None, help="instances to try at most (default 4 x episodes)")
    d.add_argument("-o", "--output", required=True, metavar="FILE.pkl", help="output SceneMover pickle (never overwritten)")
    d.set_defaults(func=run_dataset)


def _register_il(what) -> None:
    il = what.add_parser("il", help="imitation learning on expert episodes",
                         description="Masked cross-entropy on the expert's moves (Adam lr 1e-4, batches of 64 decisions).")
    il.add_argument("--data", nargs="+", required=True, metavar="FILE", help="expert data files (SceneMover pickles with actions)")
    il.add_argument("--epochs", type=positive_int, default=30, help="epochs in total, counting resumed ones (default 30)")
    il.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate (default 1e-4, the paper's)")
    il.add_argument("--batch-frames", type=positive_int, default=64, help="decisions per batch, whole episodes (default 64)")
    il.add_argument("--value-coef", type=float, default=0.1, help="value-loss coefficient (default 0.1)")
    il.add_argument("--val-fraction", type=float, default=0.1, help="episodes held out for validation (default 0.1)")
    il.add_argument("--seed", type=seed, default=0, help="split, shuffling and initial weights (default 0)")
    il.add_argument("--arch", help="network architecture (default paper; a resumed run keeps its checkpoint's)")
    il.add_argument("--threads", type=positive_int, default=1, help="torch threads (default 1)")
    add_worker_options(il)
    _add_checkpoint_options(il, "epoch", "imitation checkpoint (default: start afresh)")
    il.set_defaults(func=run_il)


def _add_checkpoint_options(parser: argparse.ArgumentParser, unit: str, resume_what: str) -> None:
    """A training run's ``-o`` (its checkpoint, written every ``unit``), ``--resume`` and ``--plot``."""
    parser.add_argument("-o", "--output", required=True, metavar="CKPT",
                        help=f"checkpoint, written every {unit} (an existing one is refused unless resumed)")
    parser.add_argument("--resume", metavar="CKPT", help=f"continue from this {resume_what}")
    parser.add_argument("--plot", metavar="PNG", help=f"training-curve plot, redrawn every {unit} (default none)")


def _register_ppo(what) -> None:
    from npmo.policies.training.dataset import PPO_SEED_BASE

    pp = what.add_parser("ppo", help="PPO from imitation weights on generated instances",
                         description="PPO (clip 0.2, value 0.5, entropy 0.001, lr 2e-4, GAE 0.99/0.95) with parallel rollout workers.")
    pp.add_argument("--init", metavar="CKPT", help="imitation checkpoint to start from, or 'scratch' for fresh weights "
                                                   "(the paper's PPO-only rows); required unless --resume")
    pp.add_argument("--arch", help="architecture of fresh weights with --init scratch (default paper; a resumed run "
                                   "keeps its checkpoint's)")
    pp.add_argument("--iterations", type=positive_int, default=100, help="iterations in total, counting resumed ones (default 100)")
    pp.add_argument("--episodes", type=positive_int, default=8, help="episodes per iteration over all workers (default 8)")
    add_worker_options(pp)
    pp.add_argument("--objects", type=positive_int, nargs="+", default=[5, 10, 15, 20], help="object counts, round-robin (default 5 10 15 20)")
    pp.add_argument("--seed", type=seed, default=PPO_SEED_BASE, help=f"rollout instance and sampling seed (default {PPO_SEED_BASE})")
    pp.add_argument("--lr", type=float, default=2e-4, help="Adam learning rate (default 2e-4, the paper's)")
    pp.add_argument("--update-epochs", type=positive_int, default=4, help="passes over each iteration's batch (default 4)")
    pp.add_argument("--minibatch-frames", type=positive_int, default=128, help="decisions per minibatch, whole episodes (default 128)")
    pp.add_argument("--threads", type=positive_int, default=1, help="torch threads of the update (default 1)")
    _add_checkpoint_options(pp, "iteration", "PPO checkpoint (default: start from --init)")
    pp.set_defaults(func=run_ppo)


def _register_distill(what) -> None:
    from npmo.policies.training.dataset import DISTILL_SEED_BASE

    ds = what.add_parser("distill", help="search distillation: the network trained on the targets of the search it guides",
                         description="Rounds of self-play with network-guided MCTS on generated instances (a simulation "
                                     "budget, no clock), each decision's target the played move mixed with the root's "
                                     "visit distribution, then cross-entropy and value training on the last rounds' "
                                     "episodes (policies/training/distill.py).")
    ds.add_argument("--init", metavar="CKPT", help="checkpoint to start from (imitation, PPO or distillation), or 'scratch'; "
                                                   "required unless --resume")
    ds.add_argument("--arch", help="architecture of fresh weights with --init scratch (default paper)")
    ds.add_argument("--rounds", type=positive_int, default=10, help="rounds in total, counting resumed ones (default 10)")
    ds.add_argument("--episodes", type=positive_int, default=16, help="self-play episodes per round (default 16)")
    ds.add_argument("--budget-nodes", type=positive_int, default=50, help="simulations per self-play decision (default 50)")
    ds.add_argument("--epochs", type=positive_int, default=2, help="passes over the buffer per round (default 2)")
    ds.add_argument("--buffer-rounds", type=positive_int, default=4, help="rounds of episodes trained on (default 4)")
    ds.add_argument("--objects", type=positive_int, nargs="+", default=[10, 15, 20], help="object counts, round-robin (default 10 15 20)")
    ds.add_argument("--seed", type=seed, default=DISTILL_SEED_BASE, help=f"self-play instance seed (default {DISTILL_SEED_BASE})")
    ds.add_argument("--lr", type=float, default=2e-4, help="Adam learning rate (default 2e-4)")
    ds.add_argument("--threads", type=positive_int, default=1, help="torch threads of the update (default 1)")
    add_worker_options(ds)
    _add_checkpoint_options(ds, "round", "distillation checkpoint (default: start from --init)")
    ds.set_defaults(func=run_distill)


def run_distill(args: argparse.Namespace) -> int:
    from npmo.policies.training.distill import DistillConfig, train_distill

    _check_start(args, "distill", "round", "a checkpoint, or scratch", "a distillation checkpoint")
    cfg = DistillConfig(rounds=args.rounds, episodes=args.episodes, objects=tuple(args.objects), budget_nodes=args.budget_nodes,
                        epochs=args.epochs, buffer_rounds=args.buffer_rounds, lr=args.lr, seed=args.seed,
                        arch=args.arch or DEFAULT_ARCH, threads=args.threads, **_engine_fields(args))
    r = train_distill(cfg, args.output, init=args.init, resume=args.resume, plot=args.plot, command=_command_line())
    print(f"round {r['round']}: self-play success {r['self_play_success']:.2f}, policy loss {r['policy_loss']:.3f}, "
          f"agreement {r['agreement']:.2f}; {r['wall_seconds']:.0f} s -> {args.output}")
    return 0


def _fraction(text: str) -> float:
    """A number from 0 to 1 (a probability or a share)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number from 0 to 1, got {shown(text)}") from None
    if not 0.0 <= value <= 1.0:  # nan fails this too
        raise argparse.ArgumentTypeError(f"expected a number from 0 to 1, got {shown(text)}")
    return value


def _register_dqn(what) -> None:
    from npmo.policies.training.dataset import DQN_SEED_BASE

    dq = what.add_parser("dqn", help="DQN: the Q-network of the paper's DQN and MCTS+DQN rows (SceneMover's)",
                         description="Double DQN with n-step targets on generated instances: epsilon-greedy episodes over "
                                     "the legal actions on the engine's workers, a replay buffer of whole episodes (the "
                                     "LSTM runs from each first frame), a target network, optional expert "
                                     "demonstrations kept in the buffer (policies/training/dqn.py).")
    # the defaults are DQNConfig's (not imported here: it brings torch into every command's start)
    dq.add_argument("--arch", help="architecture of the fresh Q-network (default paper; a resumed run keeps its checkpoint's)")
    dq.add_argument("--iterations", type=positive_int, default=100,
                    help="iterations in total, counting resumed ones (default 100)")
    dq.add_argument("--episodes", type=positive_int, default=4,
                    help="epsilon-greedy episodes per iteration over all workers (default 4)")
    dq.add_argument("--eval-episodes", type=nonnegative_int, metavar="N", default=8,
                    help="greedy episodes per iteration on fixed instances, for the curve (default 8; 0: none)")
    dq.add_argument("--updates", type=positive_int, default=8, help="gradient steps per iteration (default 8)")
    dq.add_argument("--batch-frames", type=positive_int, default=128,
                    help="decisions per batch, whole episodes (default 128)")
    dq.add_argument("--buffer-episodes", type=positive_int, default=400,
                    help="replay buffer: the last this many episodes (default 400)")
    dq.add_argument("--demos", nargs="+", default=[], metavar="FILE",
                    help="expert data (SceneMover pickles with actions, from npmo train dataset) kept in the buffer for "
                         "good: a warm start (default none)")
    dq.add_argument("--demo-fraction", type=_fraction, default=0.25,
                    help="share of each batch from the demonstrations (default 0.25)")
    dq.add_argument("--lr", type=positive_float, default=1e-4, help="Adam learning rate (default 1e-4)")
    dq.add_argument("--n-step", type=positive_int, default=3, help="steps of reward before the bootstrap (default 3)")
    dq.add_argument("--target-every", type=positive_int, default=50,
                    help="updates between copies into the target network (default 50)")
    dq.add_argument("--epsilon-start", type=_fraction, default=1.0, help="first exploration rate (default 1.0)")
    dq.add_argument("--epsilon-end", type=_fraction, default=0.05, help="last exploration rate (default 0.05)")
    dq.add_argument("--exploration-fraction", type=_fraction, default=0.5,
                    help="share of the iterations over which epsilon falls (default 0.5)")
    dq.add_argument("--objects", type=positive_int, nargs="+", default=[5, 10],
                    help="object counts, round-robin (default 5 10)")
    dq.add_argument("--seed", type=seed, default=DQN_SEED_BASE,
                    help=f"instance, exploration and initial-weight seed (default {DQN_SEED_BASE})")
    dq.add_argument("--threads", type=positive_int, default=1, help="torch threads of the update (default 1)")
    add_worker_options(dq)
    _add_checkpoint_options(dq, "iteration", "DQN checkpoint (default: fresh weights)")
    dq.set_defaults(func=run_dqn)


def run_dqn(args: argparse.Namespace) -> int:
    from npmo.policies.network import Q_VALUES
    from npmo.policies.training.dataset import check_training_seed
    from npmo.policies.training.dqn import DQNConfig, train_dqn

    try:
        check_training_seed(args.seed)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for f in args.demos:
        _need_file(f, "data file")
    _check_arch(args)
    _check_resume(args, "dqn", "iteration", kind=Q_VALUES)
    cfg = DQNConfig(iterations=args.iterations, episodes=args.episodes, eval_episodes=args.eval_episodes,
                    updates=args.updates, batch_frames=args.batch_frames, buffer_episodes=args.buffer_episodes,
                    demos=list(args.demos), demo_fraction=args.demo_fraction, lr=args.lr, n_step=args.n_step,
                    target_every=args.target_every, epsilon_start=args.epsilon_start, epsilon_end=args.epsilon_end,
                    exploration_fraction=args.exploration_fraction, objects=tuple(args.objects), seed=args.seed,
                    arch=args.arch or DEFAULT_ARCH, threads=args.threads, **_engine_fields(args))
    r = train_dqn(cfg, args.output, resume=args.resume, plot=args.plot, command=_command_line())
    print(f"iteration {r['iteration']}: mean return {r['mean_return']:.1f}, success rate {r['success_rate']:.2f} "
          f"(epsilon {r['epsilon']:.2f}); greedy: success {r['greedy_success']:.2f}, return {r['greedy_return']:.1f}; "
          f"{r['wall_seconds']:.0f} s -> {args.output}")
    return 0


def _register_export(what) -> None:
    ex = what.add_parser("export", help="copy a checkpoint without its training state (weights, architecture, meta)",
                         description="Write a weights-only checkpoint (no optimizer state), e.g. to ship.")
    ex.add_argument("checkpoint", metavar="CKPT", help="checkpoint to read")
    ex.add_argument("-o", "--output", required=True, metavar="OUT", help="output file (never overwritten)")
    ex.set_defaults(func=run_export)
    cv = what.add_parser("convert", help="convert a pickle checkpoint of npmo 0.1 (.pt) to safetensors",
                         description="Read an npmo 0.1 checkpoint weights-only (tensors and plain data: a file naming "
                                     "any class or function is refused before anything in it runs) and write it as "
                                     "safetensors, training state included. npmo reads no other format.")
    cv.add_argument("checkpoint", metavar="OLD.pt", help="the pickle checkpoint")
    cv.add_argument("-o", "--output", required=True, metavar="NEW.safetensors", help="output file (never overwritten)")
    cv.set_defaults(func=run_convert)


def _need_file(path: str | None, what: str) -> None:
    if path and not os.path.isfile(path):
        raise UsageError(f"{what} {path} " + ("is not a regular file" if os.path.exists(path) else "does not exist"))


POLICY_VALUE = "policy-value"  # npmo.policies.network.POLICY_VALUE (not imported here: it brings torch)


def _load_checked(path: str, kind: str | None = POLICY_VALUE):
    """``(net, meta, extra)`` of a checkpoint of ``kind`` (``NetConfig.kind``; None: either), or a one-line UsageError."""
    from npmo.policies.network import load_checkpoint

    _need_file(path, "checkpoint")
    try:
        return load_checkpoint(path, with_extra=True, kind=kind)
    except ValueError as exc:  # the reader's own one line, naming the file (and how to convert an old one)
        raise UsageError(str(exc)) from None
    except Exception as exc:  # a user's file: one line, exit 2
        raise UsageError(f"{path}: not a readable npmo checkpoint ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None


def _checkpoint_output(path: str) -> None:
    """Refuse, before any work, an output checkpoint that is no new ``.safetensors`` file."""
    from npmo.policies.network import CHECKPOINT_SUFFIX

    if not path.endswith(CHECKPOINT_SUFFIX):
        raise UsageError(f"{path}: a checkpoint is written as a {CHECKPOINT_SUFFIX} file")


DEFAULT_ARCH = "paper"


def _check_arch(args) -> None:
    from npmo.policies.network import ARCHITECTURES

    if args.arch is not None and args.arch not in ARCHITECTURES:
        raise UsageError(f"unknown architecture {shown(args.arch)}; choose one of {', '.join(sorted(ARCHITECTURES))}")


def _check_start(args, stage: str, counter: str, init_what: str, resume_what: str) -> None:
    """A training run that starts from ``--init`` (a checkpoint or scratch) or continues ``--resume``:
    exactly one, a training seed, readable checkpoints, a known architecture, a resumable one."""
    from npmo.policies.training.dataset import check_training_seed
    from npmo.policies.training.ppo import SCRATCH

    if (args.init is None) == (args.resume is None):
        raise UsageError(f"give --init CKPT ({init_what}) or --resume CKPT ({resume_what})")
    try:
        check_training_seed(args.seed)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.init is not None and args.init != SCRATCH:
        _load_checked(args.init)
    _check_arch(args)
    _check_resume(args, stage, counter)


def _check_resume(args, stage: str, counter: str, kind: str = POLICY_VALUE) -> None:
    _checkpoint_output(args.output)
    if args.resume is None:
        refuse_existing(args.output)
        if args.plot:
            refuse_existing(args.plot, "plot file")
        return
    net, meta, extra = _load_checked(args.resume, kind)
    if meta.get("stage") != stage or counter not in extra:
        raise UsageError(f"{args.resume} is not a resumable {stage} checkpoint")
    if getattr(args, "arch", None) is not None:  # a network's shape is its checkpoint's: never silently another
        from npmo.policies.network import make_config

        if make_config(args.arch, kind=kind) != net.config:
            raise UsageError(f"{args.resume} holds a network of another shape than --arch {args.arch} "
                             f"({meta.get('config', {}).get('arch', 'its own')}); resume without --arch, or start a new run")
    if os.path.abspath(args.resume) != os.path.abspath(args.output):
        refuse_existing(args.output)


def run_dataset(args: argparse.Namespace) -> int:
    from npmo.policies.training.dataset import DatasetConfig, check_training_seed, generate_dataset

    try:
        check_training_seed(args.seed)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    cfg = DatasetConfig(planner=args.planner, k=args.k, episodes=args.episodes, objects=tuple(args.objects),
                        seed=args.seed, **_engine_fields(args), max_attempts=args.max_attempts)
    with progress_bar(cfg.episodes, "expert episodes") as bar:
        def tick(outcome):
            if outcome.status == "solved":
                bar.update(1)
        summary = generate_dataset(cfg, args.output, progress=tick)
    print(summary.describe())
    return 130 if summary.interrupted else 0


def run_il(args: argparse.Namespace) -> int:
    from npmo.policies.training.imitation import ILConfig, train_imitation

    for f in args.data:
        _need_file(f, "data file")
    _check_arch(args)
    if not 0 < args.val_fraction < 1:
        raise UsageError(f"--val-fraction must be between 0 and 1, got {args.val_fraction}")
    _check_resume(args, "imitation", "epoch")
    cfg = ILConfig(data=list(args.data), epochs=args.epochs, lr=args.lr, batch_frames=args.batch_frames,
                   value_coef=args.value_coef, val_fraction=args.val_fraction, seed=args.seed, arch=args.arch or DEFAULT_ARCH,
                   threads=args.threads, **_engine_fields(args))
    try:
        r = train_imitation(cfg, args.output, resume=args.resume, plot=args.plot, command=_command_line())
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"epoch {r['epoch']}: train loss {r['train_loss']:.4f} acc {r['train_acc']:.3f}, "
          f"val loss {r['val_loss']:.4f} acc {r['val_acc']:.3f}; {r['wall_seconds']:.0f} s -> {args.output}")
    return 0


def run_ppo(args: argparse.Namespace) -> int:
    from npmo.policies.training.ppo import PPOConfig, train_ppo

    _check_start(args, "ppo", "iteration", "an imitation checkpoint", "a PPO checkpoint")
    cfg = PPOConfig(iterations=args.iterations, episodes=args.episodes, **_engine_fields(args), objects=tuple(args.objects),
                    seed=args.seed, lr=args.lr, update_epochs=args.update_epochs, minibatch_frames=args.minibatch_frames,
                    threads=args.threads, arch=args.arch or DEFAULT_ARCH)
    r = train_ppo(cfg, args.output, init=args.init, resume=args.resume, plot=args.plot, command=_command_line())
    print(f"iteration {r['iteration']}: mean return {r['mean_return']:.1f}, success rate {r['success_rate']:.2f}; "
          f"{r['wall_seconds']:.0f} s -> {args.output}")
    return 0


def run_export(args: argparse.Namespace) -> int:
    from npmo.policies.network import export_checkpoint

    _checkpoint_output(args.output)
    _load_checked(args.checkpoint, kind=None)  # a policy-value network or a Q-network alike
    refuse_existing(args.output)
    export_checkpoint(args.checkpoint, args.output)
    print(f"{args.checkpoint} -> {args.output} ({os.path.getsize(args.output) / 1e6:.1f} MB, weights only)")
    return 0


def run_convert(args: argparse.Namespace) -> int:
    from npmo.policies.network import convert_checkpoint, load_checkpoint

    _checkpoint_output(args.output)
    _need_file(args.checkpoint, "checkpoint")
    refuse_existing(args.output)
    try:
        convert_checkpoint(args.checkpoint, args.output)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    load_checkpoint(args.output)  # what was written reads back
    print(f"{args.checkpoint} -> {args.output} ({os.path.getsize(args.output) / 1e6:.1f} MB, safetensors)")
    return 0


def _engine_fields(args: argparse.Namespace) -> dict:
    """A training config's engine fields from ``--engine``, ``--workers`` and ``--ray-address`` (an
    address is checked to answer before any work)."""
    engine = engine_from(args)
    return {"engine": engine.kind, "workers": engine.workers, "ray_address": engine.address}
