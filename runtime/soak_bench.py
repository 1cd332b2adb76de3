"""``npmo bench soak``: many dry runs in one process, watching what a long-lived runtime leaks.

A workcell runtime runs session after session without restarting: a MuJoCo model, an EGL
renderer, a recorder's file or a planner's thread left behind by each session adds up. The soak
runs ``sessions`` simulated sessions of small generated scenes (seeds from ``first_seed``, the
same scenes as ``npmo sim --objects N --seed S``) one after the other in this process, each
recorded to a rerun file that ``rerun rrd verify`` then checks, and after each (garbage collected)
reads the process's resident memory, its open file descriptors and its threads from ``/proc``.
Growth is measured from session ``WARM_SESSIONS`` (caches, JIT compilation and the first
renderer are in by then) to the last. Whether the sessions succeed is the loop bench's business;
here they only have to end (any outcome) and leave a readable recording.
"""

from __future__ import annotations

import gc
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable

from npmo.atomic import save_new_figure

from .config import RuntimeConfig
from .rerun_cli import verify_recording

WARM_SESSIONS = 10  # growth is measured from this session on (1-based)
RSS_GROWTH_GOAL = 0.05  # issue 17: RSS growth under 5 % from session 10 to the last
Progress = Callable[[dict], None] | None


def resident_mb() -> float:
    """This process's resident set size in MiB (``/proc/self/statm``: pages)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def open_descriptors() -> int:
    """This process's open file descriptors (``/proc/self/fd``, less the one listing it)."""
    return len(os.listdir("/proc/self/fd")) - 1


def growth(values: list[float], warm: int = WARM_SESSIONS) -> float | None:
    """Relative growth from session ``warm`` (1-based) to the last; None with too few sessions."""
    if len(values) <= warm:
        return None
    base = values[warm - 1]
    return (values[-1] - base) / base if base else None


def run_soak(sessions: int, objects: int, config: RuntimeConfig, first_seed: int = 1, progress: Progress = None,
             keep_dir: str | None = None) -> dict:
    """``sessions`` dry runs of ``objects``-object scenes in this process; per session its outcome,
    its recording's size and verification, and the process's memory, descriptors and threads
    after it. Recordings are deleted once verified, unless ``keep_dir`` keeps the ones that fail."""
    from .loop_bench import scene
    from .sim_session import run_sim_session

    started = time.perf_counter()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="npmo-soak-") as tmp:
        for k in range(sessions):
            seed = first_seed + k
            record = os.path.join(tmp, f"soak_{k + 1}.rrd")
            t0 = time.perf_counter()
            result = run_sim_session(scene(objects, seed), config, record=record, seed=seed,
                                     session_info={"bench": "soak"})
            wall = time.perf_counter() - t0
            verified, complaint = verify_recording(record)
            size = os.path.getsize(record) if os.path.exists(record) else 0
            if not verified and keep_dir is not None:
                os.makedirs(keep_dir, exist_ok=True)
                shutil.copy2(record, keep_dir)
            if os.path.exists(record):
                os.remove(record)
            outcome = result.session.outcome.value
            del result  # what a caller keeps of a session is its own business: the soak keeps only its outcome
            gc.collect()
            rows.append({"session": k + 1, "seed": seed, "outcome": outcome, "wall_s": round(wall, 2),
                         "recording_bytes": size, "recording_verified": verified, "complaint": complaint,
                         "rss_mb": round(resident_mb(), 2), "open_fds": open_descriptors(),
                         "threads": threading.active_count()})
            if progress:
                progress(rows[-1])
    return summarise(rows, objects, first_seed, time.perf_counter() - started)


def summarise(rows: list[dict], objects: int, first_seed: int, runtime_s: float) -> dict:
    rss = [r["rss_mb"] for r in rows]
    fds = [r["open_fds"] for r in rows]
    threads = [r["threads"] for r in rows]
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    warm = min(WARM_SESSIONS, len(rows))
    return {
        "sessions": len(rows), "objects": objects, "first_seed": first_seed, "warm_session": warm,
        "rss_mb_first": rss[0] if rss else None, "rss_mb_warm": rss[warm - 1] if rss else None,
        "rss_mb_last": rss[-1] if rss else None, "rss_mb_max": max(rss) if rss else None,
        "rss_growth": growth(rss), "rss_growth_goal": RSS_GROWTH_GOAL,
        "open_fds_warm": fds[warm - 1] if fds else None, "open_fds_last": fds[-1] if fds else None,
        "open_fds_leaked": (fds[-1] - fds[warm - 1]) if len(fds) > WARM_SESSIONS else None,
        "threads_warm": threads[warm - 1] if threads else None, "threads_last": threads[-1] if threads else None,
        "recordings_verified": sum(r["recording_verified"] for r in rows),
        "recording_bytes_median": sorted(r["recording_bytes"] for r in rows)[len(rows) // 2] if rows else 0,
        "outcomes": outcomes, "runtime_s": round(runtime_s, 1), "load_average": list(os.getloadavg()),
        "results": rows,
    }


def soak_verdict(r: dict) -> list[str]:
    """What the soak found wrong against the goals (empty: none)."""
    problems = []
    if r["rss_growth"] is not None and r["rss_growth"] >= r["rss_growth_goal"]:
        problems.append(f"resident memory grew {r['rss_growth'] * 100:.1f} % from session {r['warm_session']} "
                        f"(goal under {r['rss_growth_goal'] * 100:g} %)")
    if r["open_fds_leaked"]:
        problems.append(f"{r['open_fds_leaked']} file descriptors more open after the last session than after "
                        f"session {r['warm_session']}")
    if r["threads_last"] is not None and r["threads_warm"] is not None and r["threads_last"] > r["threads_warm"]:
        problems.append(f"{r['threads_last'] - r['threads_warm']} threads more alive")
    if r["recordings_verified"] < r["sessions"]:
        problems.append(f"{r['sessions'] - r['recordings_verified']} recordings failed rerun rrd verify")
    return problems


def format_soak(r: dict) -> str:
    def pct(v: float | None) -> str:
        return "-" if v is None else f"{v * 100:+.1f} %"

    outcomes = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()))
    lines = [
        f"soak: {r['sessions']} dry runs of {r['objects']}-object scenes in one process (seeds {r['first_seed']}-"
        f"{r['first_seed'] + r['sessions'] - 1}), {r['runtime_s']:.0f} s, load average {r['load_average'][0]:.2f}",
        f"resident memory (MiB)   first {r['rss_mb_first']}, session {r['warm_session']} {r['rss_mb_warm']}, "
        f"last {r['rss_mb_last']}, max {r['rss_mb_max']}; growth from session {r['warm_session']} "
        f"{pct(r['rss_growth'])}   goal < {r['rss_growth_goal'] * 100:g} %",
        f"open file descriptors   session {r['warm_session']} {r['open_fds_warm']}, last {r['open_fds_last']}   "
        f"goal no growth",
        f"threads                 session {r['warm_session']} {r['threads_warm']}, last {r['threads_last']}",
        f"recordings verified     {r['recordings_verified']} / {r['sessions']} (rerun rrd verify; median "
        f"{r['recording_bytes_median'] / 2**20:.1f} MiB)",
        f"outcomes                {outcomes}",
    ]
    problems = soak_verdict(r)
    lines.append("verdict                 " + ("; ".join(problems) if problems else "flat: nothing leaked"))
    return "\n".join(lines)


def plot_soak(r: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = r["results"]
    x = [row["session"] for row in rows]
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a.plot(x, [row["rss_mb"] for row in rows], marker=".")
    a.axvline(r["warm_session"], color="grey", lw=0.8, ls="--")
    a.set_ylabel("resident memory (MiB)")
    a.set_title(f"soak: {r['sessions']} sessions, {r['objects']} objects each")
    b.plot(x, [row["open_fds"] for row in rows], marker=".", label="open file descriptors")
    b.plot(x, [row["threads"] for row in rows], marker=".", label="threads")
    b.set_xlabel("session")
    b.legend()
    fig.tight_layout()
    save_new_figure(fig, path, dpi=120)
