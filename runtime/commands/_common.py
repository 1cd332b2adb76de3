"""Helpers shared by the subcommands: configs and their ``--set`` overrides, planner options, progress bars."""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence

from npmo.policies.planners import DEFAULT_BUDGET_NOTE, DEFAULT_GREEDY_K, PLANNERS, Budget, UnknownPlannerError, make_planner
from npmo.quoting import safe_name, shown


LONGEST_PATH = 240  # characters of a path printed as it stands (longer or unprintable ones quoted short)


class UsageError(Exception):
    """A mistake in what the user asked for; printed as one line, exit code 2."""


def refuse_existing(path: str | None, what: str = "output file", make_folders: bool = False) -> None:
    """Stop before any work where an output could not be written at the end: it exists (outputs are
    never overwritten, a dangling link included), or its folder is missing, not a folder or not
    writable. ``make_folders``: the command creates missing folders, so the nearest existing one
    must be writable."""
    if not path:
        return
    shown_path = safe_name(path, LONGEST_PATH)
    if os.path.lexists(path):
        raise UsageError(f"{shown_path} exists; choose another {what} (nothing is overwritten)")
    folder: str = os.path.dirname(os.path.abspath(path))

    def shown_folder() -> str:
        return safe_name(folder, LONGEST_PATH)

    while make_folders and not os.path.lexists(folder) and folder != os.path.dirname(folder):
        folder = os.path.dirname(folder)
    if not os.path.lexists(folder):
        raise UsageError(f"{shown_path}: the folder {shown_folder()} does not exist; create it or choose another {what}")
    if not os.path.isdir(folder):
        raise UsageError(f"{shown_path}: {shown_folder()} is not a folder; choose another {what}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{shown_path}: the folder {shown_folder()} is not writable; choose another {what}")


def write_json(path: str, data, indent: int = 1) -> None:
    """Write ``data`` as strict JSON (``strict_json``) to a new file, never overwriting one, whole
    or not at all (:func:`npmo.atomic.write_new`). A mapping gets its ``provenance`` (commit,
    package versions, host, cores, load: :func:`npmo.results.provenance`) unless it has one."""
    import json

    from npmo.atomic import write_new_text
    from npmo.results import provenance, strict_json

    if isinstance(data, dict) and "provenance" not in data:
        data = {**data, "provenance": provenance()}
    write_new_text(path, json.dumps(strict_json(data), indent=indent, allow_nan=False))


def _int_at_least(text: str, minimum: int, what: str) -> int:
    """``text`` as an integer of at least ``minimum``; else one line, ``expected {what}, got ...``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {shown(text)}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "a positive integer")


def nonnegative_int(text: str) -> int:
    """A whole number, 0 or more (a count that may be none)."""
    return _int_at_least(text, 0, "a whole number, 0 or more")


MAX_SEED = 2**63 - 1  # torch, numpy and numba all take a seed this large
MAX_BUDGET_SECONDS = 3600.0  # an hour per decision: past it a session of 50 pushes would take two days


def seed(text: str) -> int:
    """A ``--seed``: an integer 0..2**63 - 1 (numpy refuses negative seeds, torch larger ones)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a seed, an integer 0..{MAX_SEED}, got {shown(text)}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a seed, an integer 0..{MAX_SEED}, got {shown(value)}")
    return value


def positive_float(text: str, upper: float = math.inf) -> float:
    """A positive finite number (``nan``, ``inf``, 0 and negatives refused), at most ``upper``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {shown(text)}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {shown(text)}")
    if value > upper:
        raise argparse.ArgumentTypeError(f"expected at most {upper:g}, got {shown(text)}")
    return value


def budget_seconds(text: str) -> float:
    """A ``--budget-seconds``: positive, finite, at most an hour per decision."""
    return positive_float(text, MAX_BUDGET_SECONDS)


def add_set_option(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable) beside a command's ``--config``."""
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        help="override a key of --config, e.g. --set motion.slide_speed=0.04 (a dotted key, the value "
                             "read as YAML; repeatable; checked like the file)")


def load_runtime_config(path, settings: Sequence[str] = ()):
    """The runtime config in ``path`` with ``--set``'s ``settings`` applied, or a UsageError with every problem."""
    from npmo.runtime.config import ConfigError, apply_overrides, load_config

    try:
        config = load_config(path)
        return apply_overrides(config, list(settings)) if settings else config
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def with_flags(config, flags: dict):
    """``config`` with a command's own flags set (``{dotted.key: value}``), checked like the file
    (the errors name it), or a UsageError."""
    from npmo.runtime.config import ConfigError, with_settings

    try:
        return with_settings(config, flags) if flags else config
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def load_handeye_config(path: str, settings: Sequence[str] = ()):
    """The hand-eye calibration config in ``path`` with ``--set``'s ``settings``, or a UsageError."""
    from npmo.calibration.handeye_config import ConfigError, load_config

    try:
        return load_config(path, list(settings))
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def add_planner_options(parser: argparse.ArgumentParser, default: str = "mcts") -> None:
    parser.add_argument("--planner", default=default, choices=sorted(PLANNERS), help=f"planner to use (default {default})")
    parser.add_argument("--k", type=positive_int, default=DEFAULT_GREEDY_K,
                        help=f"greedy-k: randomized greedy runs per plan (default {DEFAULT_GREEDY_K})")
    parser.add_argument("--budget-seconds", type=budget_seconds, default=None, help=f"look-ahead time limit per decision (default: the planner's own; {DEFAULT_BUDGET_NOTE})")


def planner_factory(args: argparse.Namespace):
    options = {"k": args.k} if args.planner == "greedy-k" else {}
    budget = Budget(seconds=args.budget_seconds)
    try:
        make_planner(args.planner, budget, **options)
    except UnknownPlannerError as exc:
        raise UsageError(str(exc)) from None
    return lambda: make_planner(args.planner, budget, **options)


def add_worker_options(parser: argparse.ArgumentParser) -> None:
    """``--engine``, ``--workers``, ``--ray-address``: where the episodes run (``npmo.parallel``)."""
    from npmo.parallel import ENGINES, default_workers

    parser.add_argument("--engine", choices=ENGINES, default="ray",
                        help="ray (default: a local Ray instance, or the cluster at --ray-address) or processes (a "
                             "process pool on this host, without Ray)")
    parser.add_argument("--workers", type=positive_int, default=default_workers(),
                        help=f"episodes side by side (default: this host's cores, {default_workers()}; 1 with no "
                             "--ray-address runs in this process; decision times are per worker)")
    parser.add_argument("--ray-address", metavar="HOST:PORT",
                        help="a running Ray cluster's head (its GCS port, 6379 by default) instead of a local instance")


def add_engine_options(parser: argparse.ArgumentParser, shardable: bool = True) -> None:
    """A benchmark's :func:`add_worker_options`, the journal's ``--resume`` and, for benchmarks
    whose shards ``npmo bench merge`` merges, ``--shard``."""
    add_worker_options(parser)
    parser.add_argument("--resume", action="store_true",
                        help="continue the run whose journal (OUT.episodes.jsonl beside --json) an interruption left: "
                             "only the episodes it lacks run")
    if shardable:
        parser.add_argument("--shard", metavar="I/N", default="1/1",
                            help="run only part I of N (every N-th episode); merge the shards' journals with npmo bench merge")


def engine_from(args: argparse.Namespace):
    """The :class:`npmo.parallel.Engine` the options name (a cluster address is checked to answer)."""
    from npmo.parallel import Engine, EngineError, check_address

    try:
        engine = Engine(args.engine, args.workers, args.ray_address)
        if engine.address is not None:
            check_address(engine.address)
    except EngineError as exc:
        raise UsageError(str(exc)) from None
    return engine


def journal_path(json_path: str) -> str:
    """The journal beside a benchmark's ``--json OUT``: ``OUT`` without its suffix, ``.episodes.jsonl``."""
    return os.path.splitext(json_path)[0] + ".episodes.jsonl"


def open_journal(args: argparse.Namespace, identity: dict):
    """(journal, shard) for a resumable benchmark: a new journal beside ``--json`` (refused where
    one exists: it may be an interrupted run's), or with ``--resume`` the interrupted one."""
    from npmo.journal import Journal, Shard

    try:
        shard = Shard.parse(getattr(args, "shard", "1/1"))
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    path = journal_path(args.json)
    if args.resume:
        return Journal.resume(path, identity, shard), shard
    if os.path.lexists(path):
        raise UsageError(f"{safe_name(path, LONGEST_PATH)} exists (an interrupted run's journal?); continue it with --resume, "
                         "or choose another --json")
    refuse_existing(path, "journal")
    return Journal.create(path, identity, shard), shard


def check_live_viewer(record: str | None) -> None:
    """``--viewer``: a recording to show, a display to show it on, and the viewer installed."""
    from npmo.runtime.rerun_cli import has_display, rerun_executable

    if not record:
        raise UsageError("--viewer shows the session's recording as it is written: give --record FILE.rrd too "
                         "(or drop --no-record)")
    if not has_display():
        raise UsageError(f"--viewer: no display (DISPLAY and WAYLAND_DISPLAY are unset); run without it and open the "
                         f"file afterwards with npmo replay {safe_name(record, LONGEST_PATH)}")
    if rerun_executable() is None:
        raise UsageError("--viewer: no rerun viewer executable found (rerun-sdk's `rerun`)")


def report_shard(journal, shard, done: dict) -> int:
    """What a shard leaves (its journal only, for ``npmo bench merge``), said in one line; exit 0."""
    print(f"shard {shard}: {len(done)} episodes in {journal.path}; when every shard is done: "
          f"npmo bench merge --json OUT JOURNAL...")
    return 0


def progress_bar(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True, leave=True)
