"""``npmo bench faults``: every injected fault (:mod:`npmo.runtime.fault_injection`) on generated
scenes in the simulated workcell, and how each session ended.

Per fault case and scene: the dry run of ``npmo sim --objects N --seed S`` with the fault in
``sim.faults``, recorded, the recording checked with ``rerun rrd verify``. A session
- *recovered* when it ended solved and MuJoCo's ground truth agrees (every object within the
  target tolerance);
- *stopped safely* when it ended without DONE, in a fault class, with every object still on the
  table (every FAULT stops the arm before anything else: the cycle's rule);
- is a *wrong result* when it ended solved and the ground truth disagrees (must be 0);
- *not struck* when it ended before the fault's call came (a scene solved in fewer pushes).
Each case strikes once, at a call in the session's middle, or keeps striking (``persistent``:
what recovery cannot fix, which must end stopped).
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable

from .config import RuntimeConfig, apply_overrides
from .fault_injection import FAULT_KINDS
from .rerun_cli import verify_recording

PERSISTENT = 100000  # calls in a row: a fault that does not go away
# (kind, the call it strikes at, how many in a row): once each, at a call the sessions reach, and
# the ones that can persist, persisting
CASES: tuple[tuple[str, int, int], ...] = (
    ("camera_drop", 3, 1), ("camera_freeze", 3, 1), ("camera_nan", 3, 1), ("camera_wrong_size", 3, 1),
    ("arm_fault", 2, 1), ("object_slip", 1, 1), ("planner_raise", 2, 1), ("planner_overrun", 2, 1),
    ("camera_drop", 2, PERSISTENT), ("camera_freeze", 2, PERSISTENT), ("arm_fault", 1, PERSISTENT),
    ("planner_raise", 1, PERSISTENT),
)
Progress = Callable[[dict], None] | None


def case_name(kind: str, count: int) -> str:
    return kind + (" (persistent)" if count >= PERSISTENT else "")


def verdict(outcome: str, within_tolerance: bool, off_table: bool, struck: bool) -> str:
    """recovered, stopped_safely, wrong_result, unsafe_stop (an object off the table) or not_struck."""
    if outcome == "solved":
        if not within_tolerance:
            return "wrong_result"
        return "recovered" if struck else "not_struck"
    if off_table:
        return "unsafe_stop"
    return "stopped_safely"


def run_case(kind: str, at: int, count: int, objects: int, seed: int, config: RuntimeConfig, record_dir: str) -> dict:
    from .loop_bench import scene
    from .sim_session import run_sim_session

    faulty = apply_overrides(config, [f"sim.faults=[{{kind: {kind}, at: {at}, count: {count}}}]"])
    record = os.path.join(record_dir, f"fault_{kind}_{count}_{seed}.rrd")
    t0 = time.perf_counter()
    result = run_sim_session(scene(objects, seed), faulty, record=record, seed=seed, session_info={"bench": "faults"})
    wall = time.perf_counter() - t0
    intact, complaint = verify_recording(record)
    if os.path.exists(record):
        os.remove(record)
    s = result.session
    off_table = bool(result.off_table)
    return {"case": case_name(kind, count), "kind": kind, "at": at, "count": count, "objects": objects, "seed": seed,
            "struck": len(result.faults_struck), "outcome": s.outcome.value,
            "failure": s.failure.value if s.failure else None,
            "verdict": verdict(s.outcome.value, result.within_tolerance, off_table, bool(result.faults_struck)),
            "recording_intact": intact, "recording_complaint": complaint, "reason": s.reason,
            "pushes": s.pushes, "recoveries": s.recoveries, "wall_seconds": round(wall, 2)}


def run_fault_bench(scenes: int, objects: int, config: RuntimeConfig, first_seed: int = 1,
                    kinds: tuple[str, ...] = FAULT_KINDS, progress: Progress = None) -> dict:
    """Every case of ``kinds`` on ``scenes`` scenes of ``objects`` objects."""
    started = time.perf_counter()
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="npmo-faults-") as record_dir:
        for kind, at, count in CASES:
            if kind not in kinds:
                continue
            for seed in range(first_seed, first_seed + scenes):
                rows.append(run_case(kind, at, count, objects, seed, config, record_dir))
                if progress:
                    progress(rows[-1])
    return summarise(rows, objects, scenes, time.perf_counter() - started)


def summarise(rows: list[dict], objects: int, scenes: int, runtime_s: float) -> dict:
    table = []
    for case in dict.fromkeys(r["case"] for r in rows):
        mine = [r for r in rows if r["case"] == case]
        count = {v: sum(r["verdict"] == v for r in mine) for v in
                 ("recovered", "stopped_safely", "wrong_result", "unsafe_stop", "not_struck")}
        table.append({"case": case, "scenes": len(mine), **count,
                      "recording_intact": sum(r["recording_intact"] for r in mine),
                      "failures": sorted({r["failure"] for r in mine if r["failure"]})})
    return {"objects": objects, "scenes": scenes, "table": table,
            "wrong_results": sum(r["verdict"] == "wrong_result" for r in rows),
            "unsafe_stops": sum(r["verdict"] == "unsafe_stop" for r in rows),
            "runtime_s": round(runtime_s, 1), "load_average": list(os.getloadavg()), "results": rows}


def format_fault_bench(r: dict) -> str:
    lines = [f"faults injected in the simulated workcell: {r['scenes']} scene(s) of {r['objects']} objects per case, "
             f"{r['runtime_s']:.0f} s, load average {r['load_average'][0]:.2f}",
             f"{'fault':<32}{'scenes':>7}{'recovered':>11}{'stopped':>9}{'wrong':>7}{'unsafe':>8}{'not struck':>12}"
             f"{'recording ok':>14}  ended as"]
    for row in r["table"]:
        lines.append(f"{row['case']:<32}{row['scenes']:>7}{row['recovered']:>11}{row['stopped_safely']:>9}"
                     f"{row['wrong_result']:>7}{row['unsafe_stop']:>8}{row['not_struck']:>12}"
                     f"{row['recording_intact']:>9} / {row['scenes']:<3}  {', '.join(row['failures']) or '-'}")
    lines.append(f"wrong results {r['wrong_results']} (goal 0); unsafe stops {r['unsafe_stops']} (goal 0); "
                 "stopped: ended without DONE in a fault class, the arm stopped first")
    return "\n".join(lines)
