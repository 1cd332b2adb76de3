"""``npmo bench loop``: the closed cycle in MuJoCo on generated scenes, against the same planner in
the grid world.

For each object count and seed, the scene ``generate_problems(N, 1, seed)[0]`` (the same as
``npmo sim --objects N --seed S``) is run twice with the same planner settings: open loop in the
grid world (the planner's own steps) and closed loop in the simulated workcell (recorded to a
rerun file, so the recording's cost is measured too). A scene succeeds when the cycle ended DONE
(outcome ``solved``) and MuJoCo's ground truth agrees: every object upright within the config's
target tolerance of its target (``success``; the ground truth to the cell, whatever the cycle said:
``success_cell``). ``wrong_done`` counts the scenes the cycle declared solved while the ground truth
has an object off its target: a silent wrong result at a workcell. A scene that did not succeed has
one ``failure_class``: ``wrong_done``; ``off_table`` (the ground truth has an object tipped or off
the table, whatever the cycle then said); else the cycle's own class
(:class:`~npmo.runtime.states.Failure`: ``perception``, ``off_grid``, ``mismatch_streak``,
``protective_stop``, ``not_reached``, ...). Success rates come with Wilson 95 % intervals. Each scene
gives every object's final true error (mm, deg). ``pushes_over_plan`` is the closed loop's pushes
over the grid world's steps, over the scenes both solved (corrective pushes included;
``corrections_per_scene`` counts those); ``seconds_per_push`` the session's wall
time over its pushes; ``planner_wait_fraction`` the share of a session's wall time spent planning
after its first decision that the arm waited for (with ``cycle.plan_ahead``, planning done while a
push ran is not waited for; ``plans_ahead_used_fraction``: the share of those plans the look after
the push let the cycle use). Failed scenes' recordings are kept
(``keep_dir``) so that a failure can be opened in rerun. Scenes that are provably infeasible (an
object walled off from its target even alone: ``GridWorld.infeasible_objects``) are skipped and
the next seed is drawn, so every count has ``seeds`` scenes a planner could solve; the skipped
seeds are listed.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from typing import Callable

import numpy as np

from npmo.policies.generator import generate_problems
from npmo.policies.grid_world import GridWorld
from npmo.journal import Journal, run_with_journal
from npmo.parallel import Engine
from npmo.results import start_commit, wilson_interval

from .config import RuntimeConfig
from .assembly import make_config_planner
from .sim_session import run_sim_session

STAGES = ("perceive", "plan", "execute", "record")


def grid_world_steps(problem, config: RuntimeConfig, seed: int) -> tuple[bool, int]:
    """(solved, steps) of the configured planner in the grid world from the scene's initial layout."""
    world = GridWorld(problem)
    planner = make_config_planner(config)
    planner.reset(world, seed=config.planner.seed + seed)
    state = world.initial_state()
    while not state.done:
        action = planner.act(state.copy())
        if action is None:
            break
        world.step(state, *action)
    return bool(state.success), int(state.steps)


def scene(objects: int, seed: int):
    """The scene ``npmo sim --objects N --seed S`` runs."""
    return generate_problems(objects, 1, seed)[0]


def feasible_seeds(objects: int, count: int, first_seed: int) -> tuple[list[int], list[int]]:
    """The first ``count`` seeds from ``first_seed`` whose scene is not provably infeasible, and those skipped."""
    chosen: list[int] = []
    skipped: list[int] = []
    seed = first_seed
    while len(chosen) < count:
        (skipped if GridWorld(scene(objects, seed)).infeasible_objects() else chosen).append(seed)
        seed += 1
    return chosen, skipped


def is_wrong_done(outcome: str, within_tolerance: bool) -> bool:
    """The cycle said solved, but the ground truth has an object off its target."""
    return outcome == "solved" and not within_tolerance


def failure_class(outcome: str, within_tolerance: bool, off_table: bool, failure: str | None) -> str | None:
    """None for a success (solved, and the ground truth agrees); else the one word the scene failed on."""
    if outcome == "solved" and within_tolerance:
        return None
    if is_wrong_done(outcome, within_tolerance):
        return "wrong_done"
    if off_table:
        return "off_table"
    return failure or outcome


def planner_wait_seconds(plan_seconds: list[float]) -> float:
    """The planning time the arm waited for, after the session's first decision."""
    return float(sum(plan_seconds[1:]))


def run_scene(objects: int, seed: int, config: RuntimeConfig, record_dir: str, keep_dir: str | None = None) -> dict:
    """One scene, open and closed loop; its recording is kept in ``keep_dir`` when it failed."""
    problem = scene(objects, seed)
    t0 = time.perf_counter()
    grid_solved, grid_steps = grid_world_steps(problem, config, seed)
    grid_s = time.perf_counter() - t0
    record = os.path.join(record_dir, f"loop_{objects}_{seed}.rrd")
    t0 = time.perf_counter()
    result = run_sim_session(problem, config, record=record, seed=seed, session_info={"bench": "loop"})
    wall = time.perf_counter() - t0
    s = result.session
    stages = s.stage_seconds()
    truth = result.to_json()["ground_truth_errors"] or []
    off_table = any(not e["on_table"] for e in truth)
    failure = failure_class(s.outcome.value, result.within_tolerance, off_table,
                            s.failure.value if s.failure else None)
    record_bytes = os.path.getsize(record) if os.path.exists(record) else 0
    kept = None
    if os.path.exists(record):
        if failure is not None and keep_dir is not None:
            os.makedirs(keep_dir, exist_ok=True)
            kept = shutil.move(record, os.path.join(keep_dir, os.path.basename(record)))
        else:
            os.remove(record)
    wait = planner_wait_seconds(stages.get("plan", []))
    return {
        "objects": objects, "seed": seed, "success": failure is None, "success_cell": result.at_target,
        "wrong_done": is_wrong_done(s.outcome.value, result.within_tolerance), "outcome": s.outcome.value,
        "failure_class": failure, "recording": kept,
        "reason": s.reason, "off_target": result.off_target, "not_within": result.not_within(),
        "true_errors": [{k: e[k] for k in ("name", "position_error_mm", "yaw_error_deg", "on_table", "off_table_why",
                                     "within_tolerance")}
                        for e in truth],
        "pushes": s.pushes, "corrections": s.counts.corrections if s.counts else 0, "mismatches": s.mismatches,
        "recoveries": s.recoveries,
        "grid_solved": grid_solved, "grid_steps": grid_steps, "grid_seconds": round(grid_s, 3),
        "wall_seconds": round(wall, 2), "sim_seconds": round(result.sim_seconds, 2), "record_bytes": record_bytes,
        "session_seconds": round(s.wall_seconds, 2), "planner_wait_seconds": round(wait, 3),
        "plans_ahead": {"used": s.counts.plans_ahead_used if s.counts else 0,
                        "discarded": s.counts.plans_ahead_discarded if s.counts else 0},
        "cycle_seconds": {k: [round(v, 4) for v in stages.get(k, [])] for k in STAGES},
    }


def _scene_worker(job) -> dict:
    objects, seed, config, keep_dir = job
    with tempfile.TemporaryDirectory(prefix="npmo-loop-") as record_dir:  # the worker's own disk
        return run_scene(objects, seed, config, record_dir, keep_dir)


def identity(objects: list[int], seeds: int, config: RuntimeConfig, first_seed: int = 1) -> dict:
    """Everything that decides the loop benchmark's results (a journal resumes only the same run)."""
    return {"benchmark": "loop", "objects": list(objects), "seeds": seeds, "first_seed": first_seed,
            "settings": config.to_dict(), "commit": start_commit()}


def run_loop_bench(objects: list[int], seeds: int, config: RuntimeConfig, first_seed: int = 1,
                   engine: Engine = Engine(workers=1), progress: Callable[[dict], None] | None = None,
                   keep_dir: str | None = None, journal: Journal | None = None) -> dict:
    """Every count's scenes on ``engine``, each scene's row streamed to ``journal`` as it finishes
    (a resumed journal's scenes are not run again); ``keep_dir``: where failed scenes' recordings
    are kept (None: dropped)."""
    jobs, skipped = [], {}
    for n in objects:
        chosen, skipped[str(n)] = feasible_seeds(n, seeds, first_seed)
        jobs += [(f"{n}/{s}", (n, s, config, keep_dir)) for s in chosen]
    earlier = len(journal.done) if journal is not None else 0
    t0 = time.perf_counter()
    done = run_with_journal(_scene_worker, jobs, engine, journal,
                            progress=lambda key, row: progress(row) if progress else None)
    wall = time.perf_counter() - t0
    results = sorted(done.values(), key=lambda r: (r["objects"], r["seed"]))
    out = summarise(results, config, wall, engine.workers)
    out["engine"] = engine.describe()
    out["scenes_from_journal"] = earlier  # a resumed run: scenes an earlier invocation ran (wall_seconds is this one's)
    out["skipped_infeasible_seeds"] = skipped
    out["kept_recordings"] = keep_dir
    return out


def summarise(results: list[dict], config: RuntimeConfig, wall: float, workers: int) -> dict:
    out: dict = {"success_rate": {}, "success_interval_95": {}, "success_rate_cell": {}, "wrong_done": {},
                 "failure_classes": {}, "success_rate_where_grid_solved": {},
                 "pushes_over_plan": {}, "corrections_per_scene": {}, "grid_success_rate": {}, "mismatches_per_scene": {},
                 "seconds_per_push": {}, "planner_wait_fraction": {}, "plans_ahead_used_fraction": {},
                 "final_position_error_mm": {}, "final_yaw_error_deg": {}, "cycle_seconds": {}, "results": results}
    for n in sorted({r["objects"] for r in results}):
        rows = [r for r in results if r["objects"] == n]
        both = [r for r in rows if r["success"] and r["grid_solved"] and r["grid_steps"] > 0]
        grid_ok = [r for r in rows if r["grid_solved"]]
        wins = sum(bool(r["success"]) for r in rows)
        out["success_rate"][str(n)] = wins / len(rows)
        out["success_interval_95"][str(n)] = [round(v, 4) for v in wilson_interval(wins, len(rows))]
        classes: dict[str, int] = {}
        for r in rows:
            if r.get("failure_class"):
                classes[r["failure_class"]] = classes.get(r["failure_class"], 0) + 1
        out["failure_classes"][str(n)] = dict(sorted(classes.items(), key=lambda kv: (-kv[1], kv[0])))
        pushed = [r for r in rows if r["pushes"] > 0 and r.get("session_seconds")]
        out["seconds_per_push"][str(n)] = round(float(np.median([r["session_seconds"] / r["pushes"] for r in pushed])), 3) \
            if pushed else None
        session_s = sum(r.get("session_seconds", 0.0) for r in rows)
        out["planner_wait_fraction"][str(n)] = round(sum(r.get("planner_wait_seconds", 0.0) for r in rows) / session_s, 4) \
            if session_s > 0 else None
        used = sum(r.get("plans_ahead", {}).get("used", 0) for r in rows)
        made = used + sum(r.get("plans_ahead", {}).get("discarded", 0) for r in rows)
        out["plans_ahead_used_fraction"][str(n)] = round(used / made, 4) if made else None
        out["success_rate_cell"][str(n)] = float(np.mean([r["success_cell"] for r in rows]))
        out["wrong_done"][str(n)] = sum(bool(r["wrong_done"]) for r in rows)
        for key, name in (("position_error_mm", "final_position_error_mm"), ("yaw_error_deg", "final_yaw_error_deg")):
            out[name][str(n)] = _spread([e[key] for r in rows for e in r["true_errors"] if e[key] is not None])
        out["grid_success_rate"][str(n)] = float(np.mean([r["grid_solved"] for r in rows]))
        out["success_rate_where_grid_solved"][str(n)] = float(np.mean([r["success"] for r in grid_ok])) if grid_ok else None
        out["pushes_over_plan"][str(n)] = float(np.sum([r["pushes"] for r in both]) / np.sum([r["grid_steps"] for r in both])) \
            if both else None
        out["mismatches_per_scene"][str(n)] = float(np.mean([r["mismatches"] for r in rows]))
        out["corrections_per_scene"][str(n)] = float(np.mean([r.get("corrections", 0) for r in rows]))
    out["wrong_done_total"] = sum(bool(r["wrong_done"]) for r in results)
    for stage in STAGES:
        values = [v for r in results for v in r["cycle_seconds"][stage]]
        out["cycle_seconds"][stage] = {"median": float(np.median(values)) if values else None,
                                       "mean": float(np.mean(values)) if values else None,
                                       "p95": float(np.percentile(values, 95)) if values else None, "count": len(values)}
    out["settings"] = config.to_dict()
    out["wall_seconds"] = round(wall, 1)
    out["workers"] = workers
    out["load_average"] = list(os.getloadavg())
    return out


def _spread(values: list[float]) -> dict:
    """Median, p95 and max of the final errors (None each when there are none)."""
    if not values:
        return {"median": None, "p95": None, "max": None, "count": 0}
    return {"median": round(float(np.median(values)), 3), "p95": round(float(np.percentile(values, 95)), 3),
            "max": round(float(np.max(values)), 3), "count": len(values)}


def format_loop_bench(r: dict) -> str:
    tol = r["settings"]["perception"]
    lines = [f"closed loop in MuJoCo, planner {r['settings']['planner']['name']} "
             f"({r['settings']['planner']['budget_seconds']} s per decision); {len(r['results'])} scenes in "
             f"{r['wall_seconds']:.0f} s with {r['workers']} workers; load average {r['load_average'][0]:.2f}",
             f"success: ground truth within {tol['target_tolerance_mm']:g} mm and {tol['target_tolerance_deg']:g} deg "
             f"of the targets (cell: to the cell); wrong done: declared solved, ground truth off",
             f"{'objects':>7s} {'success':>8s} {'goal':>6s} {'cell':>5s} {'wrong done':>10s} {'grid SR':>8s} "
             f"{'SR | grid solved':>17s} {'pushes/plan':>12s} {'goal':>6s} {'mismatch/scene':>15s} "
             f"{'err p95 mm':>10s} {'deg':>5s} {'s/push':>6s} {'plan wait':>9s}"]
    for n in r["success_rate"]:
        ratio = r["pushes_over_plan"][n]
        cond = r["success_rate_where_grid_solved"][n]
        mm, deg = r["final_position_error_mm"][n]["p95"], r["final_yaw_error_deg"][n]["p95"]
        lo, hi = r["success_interval_95"][n]
        per_push, wait = r["seconds_per_push"][n], r["planner_wait_fraction"][n]
        lines.append(f"{n:>7s} {r['success_rate'][n] * 100:3.0f}% [{lo * 100:.0f}-{hi * 100:.0f}] {'>=95%':>6s} "
                     f"{r['success_rate_cell'][n] * 100:4.0f}% "
                     f"{r['wrong_done'][n]:10d} {r['grid_success_rate'][n] * 100:7.0f}% "
                     f"{'-' if cond is None else f'{cond * 100:.0f}%':>17s} {'-' if ratio is None else f'{ratio:.3f}':>12s} "
                     f"{'<=1.2':>6s} {r['mismatches_per_scene'][n]:15.2f} "
                     f"{'-' if mm is None else f'{mm:.2f}':>10s} {'-' if deg is None else f'{deg:.1f}':>5s} "
                     f"{'-' if per_push is None else f'{per_push:.1f}':>6s} {'-' if wait is None else f'{wait * 100:.1f}%':>9s}")
    lines.append("success: [Wilson 95 % interval]; failure classes: " + "; ".join(
        f"{n} objects: " + (", ".join(f"{k} {v}" for k, v in c.items()) or "none")
        for n, c in r["failure_classes"].items()))
    ahead = r.get("plans_ahead_used_fraction", {})
    if any(v is not None for v in ahead.values()):
        lines.append("plans made while pushing, used: " + "; ".join(
            f"{n} objects {'-' if v is None else f'{v * 100:.0f} %'}" for n, v in ahead.items()))
    lines.append("per-cycle seconds   median     mean      p95")
    for stage, v in r["cycle_seconds"].items():
        if v["median"] is not None:
            lines.append(f"  {stage:14s} {v['median']:9.3f} {v['mean']:8.3f} {v['p95']:8.3f}")
    skipped = {n: s for n, s in r.get("skipped_infeasible_seeds", {}).items() if s}
    if skipped:
        lines.append("skipped (provably infeasible): " + "; ".join(f"{n} objects seeds {s}" for n, s in skipped.items()))
    for x in (x for x in r["results"] if not x["success"]):
        kind = "WRONG DONE" if x["wrong_done"] else "failed"
        off = x.get("not_within") or []
        more = f"; and {len(off) - 3} more" if len(off) > 3 else ""
        truth = f"; ground truth: {'; '.join(off[:3])}{more}" if off else ""
        kept = f"; recording {x['recording']}" if x.get("recording") else ""
        lines.append(f"  {kind} [{x.get('failure_class')}]: {x['objects']} objects seed {x['seed']}: {x['outcome']}: "
                     f"{x['reason']} (grid world: {'solved in ' + str(x['grid_steps']) if x['grid_solved'] else 'not solved'})"
                     f"{truth}{kept}")
    return "\n".join(lines)
