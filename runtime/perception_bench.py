"""``npmo bench perception``: poses, identities, occupancy IoU and latency on rendered, noisy frames.

Two suites. ``standard`` (today's): each layout is a generated instance (5-20 objects, seeded)
built in the MuJoCo workcell with the arm at home; the clean depth is rendered once and the
SR300-like noise applied (seeded), so the noise sweep re-uses the same renders at scaled noise;
depth only. ``hard`` (:mod:`npmo.runtime.hard_layouts`): the generator's initial scenes, layouts
after simulated pushes (objects off their cells, turned, pressed together and against walls) and
thin bars beside walls, placed at continuous poses and settled; RGB-D frames from home plus the
views from above that perception asks for (:mod:`npmo.runtime.bench_views`; the arm teleported).

Perception gets the scenario (shapes, walls, target) and the camera pose from the arm's joints (FK
and the mount), never the truth; it is scored against ``SimWorkcell.ground_truth()``, read back
from MuJoCo after placing (:mod:`npmo.perception.evaluation`). Latency is perception's wall time on
one thread: per 640 x 480 frame in the standard suite, per fused look (all its perceive calls, no
rendering) in the hard one. It lives in the runtime, not in perception, because it needs the
simulator: perception itself imports none.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import numpy as np

from npmo.atomic import save_new_figure
from npmo.drivers.types import DepthFrame
from npmo.perception.camera_pose import CameraPoseFromArm
from npmo.perception.config import PerceptionConfig
from npmo.perception.evaluation import (BOUNDARY_MARGIN_DEG, BOUNDARY_MARGIN_M, PerceptionScore, beyond_two_sigmas,
                                        score_layout, score_result, spread)
from npmo.perception.pipeline import Perceiver
from npmo.perception.result import PerceptionResult
from npmo.policies.generator import generate_problem
from npmo.policies.problem import Problem
from npmo.quoting import shown
from npmo.sim_backend.depth_noise import DepthNoise
from npmo.sim_backend.scene import SceneConfig
from npmo.sim_backend.sim_camera import SimDepthCamera
from npmo.sim_backend.workcell import GroundTruth, SimWorkcell

from .bench_views import BenchViews, Look, scaled_noise, take_look
from .config import PerceptionSettings, SimSettings
from .sim_session import scene_config
from .target_check import SigmaFloor
from .hard_layouts import KINDS, MAX_OBJECTS, MIN_OBJECTS, hard_layout

SUITES = ("standard", "hard")
TABLES = ("laminate", "slick")  # the runtime config's ``sim.table`` values (laminate: its default)
NOISE_SCALES = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)
HARD_NOISE_SCALES = (0.0, 1.0, 2.0, 4.0)  # the hard sweep (each a fused look per layout; x1: the run's own look)
HARD_SWEEP_STRIDE = 2  # the hard sweep looks at every other layout (fused looks are slow; the kinds still mix)
SETTLE_S = 0.2  # s of physics after placing a hard layout (objects come to rest; the truth is read after)
Progress = Callable[[dict], None] | None


def table_scene(table: str) -> tuple[SceneConfig, PerceptionConfig]:
    """The workcell physics of ``table`` (as ``sim.table`` names them) and perception's defaults for its
    objects and walls (laminate: 5 mm tiles, 3 cm walls; slick: 15 mm parts, 5 cm walls)."""
    if table not in TABLES:
        raise ValueError(f"unknown table {shown(table)}: expected one of {', '.join(TABLES)}")
    scene = scene_config(SimSettings(table=table))  # type: ignore[arg-type]  # checked above
    return scene, PerceptionConfig.for_object_height(scene.object_height, scene.wall_height)


def _depth_only_camera(cell: SimWorkcell) -> SimDepthCamera:
    """The standard suite's camera: clean depth, no colour (as the suite always was)."""
    return SimDepthCamera(cell, noise=DepthNoise(enabled=False), color=False)


def _new_figures(score: PerceptionScore) -> dict:
    """The keys both suites add per layout (the hard suite's figures)."""
    return {"recall": round(score.recall, 6), "found": score.found, "unsure_splits": score.unsure_splits,
            "no_continuous": score.no_continuous, "near_boundary": score.near_boundary, "exact_clear": score.exact_clear,
            "position_error_mm": spread(score.position_errors_m, 1e3),
            "yaw_error_deg": spread(score.yaw_errors_deg)}


def _wrong(res: PerceptionResult, truth: GroundTruth) -> list[dict]:
    out = []
    for i, (o, t) in enumerate(zip(res.objects, truth.objects)):
        if o.pose is None or tuple(o.pose) != tuple(t.pose):
            out.append({"object": i, "perceived": list(o.pose) if o.pose else None, "truth": list(t.pose),
                        "perceived_continuous": o.continuous.to_json() if o.continuous else None,
                        "truth_continuous": t.continuous.to_json()})
    return out


def _layout_row(k: int, n: int, problem: Problem, res, truth: GroundTruth, latency: float, t_base_cam: np.ndarray,
                clean: DepthFrame, full: PerceptionScore) -> dict:
    """One standard layout's scores and diagnostics, as the JSON's ``results`` lists them."""
    sc = full.layout
    assert clean.T_base_camera is not None  # a simulated frame knows its pose
    return {
        "layout": k, "objects": n, "walls": len(problem.walls), "pose_exact": sc.exact,
        "identity_swaps": sc.swaps, "iou": sc.iou, "missing": sc.missing, "latency_ms": latency,
        "timings_ms": {a: round(b, 3) for a, b in res.timings_ms.items()},
        "diagnostics": [d.kind.value for d in res.diagnostics],
        "wrong": [{"object": i, "perceived": list(p) if p else None, "truth": list(t)}
                  for i, (p, t) in enumerate(zip(res.poses, truth.poses)) if p is None or tuple(p) != tuple(t)],
        "camera_pose_error_m": float(np.abs(t_base_cam[:3, 3] - clean.T_base_camera[:3, 3]).max()),
        **_new_figures(full), "views": 1,
    }


def _sweep_layout(sweep_rows: dict, seed: int, k: int, n: int, problem: Problem, perceiver: Perceiver, truth,
                  t_base_cam: np.ndarray, clean: DepthFrame) -> None:
    """Perceive layout ``k``'s clean render at each noise scale and add its scores to ``sweep_rows``."""
    for s in sweep_rows:
        frame_s = DepthFrame(scaled_noise(s).apply(clean.depth, np.random.default_rng([seed, k, 2])), clean.intrinsics, clean.timestamp)
        r = perceiver.perceive(frame_s, t_base_cam)
        ss = score_layout(problem, r.poses, truth)
        row = sweep_rows[s]
        row["objects"] += n
        row["exact"] += ss.exact
        row["iou"].append(ss.iou)


def _pooled(results: list[dict], latencies: list[float]) -> dict:
    """The figures both suites share, pooled over layouts (the per-layout spreads are recomputed
    from the raw errors by the caller)."""
    objects = sum(r["objects"] for r in results)
    keys = sorted({key for r in results for key in r["timings_ms"]})
    return {
        "objects": objects,
        "pose_exact": sum(r["pose_exact"] for r in results) / max(objects, 1),
        # pose_exact among the objects whose true pose is not within the margins of a rounding boundary
        "pose_exact_clear": sum(r["exact_clear"] for r in results) / max(objects - sum(r["near_boundary"] for r in results), 1),
        "near_boundary": sum(r["near_boundary"] for r in results),
        "recall": sum(r["found"] for r in results) / max(objects, 1),
        "iou_mean": float(np.mean([r["iou"] for r in results])) if results else 0.0,
        "identity_swaps": sum(r["identity_swaps"] for r in results),
        "missing": sum(r["missing"] for r in results),
        "unsure_splits": sum(r["unsure_splits"] for r in results),
        "no_continuous": sum(r["no_continuous"] for r in results),
        "views_per_look_mean": float(np.mean([r["views"] for r in results])) if results else 0.0,
        "latency_ms_median": float(np.median(latencies)) if latencies else 0.0,
        "latency_ms_p90": float(np.percentile(latencies, 90)) if latencies else 0.0,
        "timings_ms_median": {key: round(float(np.median([r["timings_ms"][key] for r in results if key in r["timings_ms"]])), 3)
                              for key in keys},
    }


def _environment(seed: int, started: float) -> dict:
    return {"seed": seed, "runtime_s": round(time.perf_counter() - started, 1), "load_average": list(os.getloadavg()),
            "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")}}


def _summary(layouts: int, seed: int, results: list[dict], latencies: list[float], sweep_rows: dict,
             errors: tuple[list[float], list[float]], started: float, table: str) -> dict:
    return {
        "suite": "standard", "table": table, "layouts": layouts, **_pooled(results, latencies),
        "position_error_mm": spread(errors[0], 1e3), "yaw_error_deg": spread(errors[1]),
        "noise_sweep": [{"noise_scale": s, "pose_exact": row["exact"] / max(row["objects"], 1),
                         "iou_mean": float(np.mean(row["iou"]))} for s, row in sweep_rows.items()],
        **_environment(seed, started),
        "results": results,
    }


def run_perception_bench(layouts: int, seed: int, sweep: bool = True, progress: Progress = None,
                         suite: str = "standard", color: bool = True, table: str = "laminate") -> dict:
    """The ``suite``'s figures on ``layouts`` layouts of ``seed`` on ``table`` (``color``: the hard
    suite's frames carry colour; the standard suite's never do)."""
    if suite == "hard":
        return run_hard_suite(layouts, seed, sweep, progress, color, table)
    if suite != "standard":
        raise ValueError(f"unknown suite {shown(suite)}: expected one of {', '.join(SUITES)}")
    scene_cfg, perception_cfg = table_scene(table)
    started = time.perf_counter()
    results = []
    sweep_rows = {s: {"objects": 0, "exact": 0, "iou": []} for s in NOISE_SCALES} if sweep else {}
    cam_pose = None
    latencies: list[float] = []
    errors: tuple[list[float], list[float]] = ([], [])
    for k in range(layouts):
        rng = np.random.default_rng([seed, k])
        n = int(rng.integers(MIN_OBJECTS, MAX_OBJECTS + 1))
        problem = generate_problem(n, rng)
        cell = SimWorkcell.build(problem, config=scene_cfg)
        if cam_pose is None:
            cam_pose = CameraPoseFromArm(cell.config.T_tool0_camera)
        with _depth_only_camera(cell) as cam:
            clean = cam.read()
        truth = cell.ground_truth()
        t_base_cam = cam_pose(cell.index.arm_q(cell.data))
        perceiver = Perceiver(problem, cell.workspace, perception_cfg)
        noise_rng = np.random.default_rng([seed, k, 1])
        frame = DepthFrame(DepthNoise().apply(clean.depth, noise_rng), clean.intrinsics, clean.timestamp)
        if k == 0:
            perceiver.perceive(frame, t_base_cam)  # warm caches and lazy imports
        t0 = time.perf_counter()
        res = perceiver.perceive(frame, t_base_cam)
        latency = (time.perf_counter() - t0) * 1e3
        latencies.append(latency)
        full = score_result(problem, res, truth.poses, [o.continuous for o in truth.objects])
        results.append(_layout_row(k, n, problem, res, truth, latency, t_base_cam, clean, full))
        errors[0].extend(full.position_errors_m)
        errors[1].extend(full.yaw_errors_deg)
        _sweep_layout(sweep_rows, seed, k, n, problem, perceiver, truth.poses, t_base_cam, clean)
        if progress:
            progress(results[-1])
    return _summary(layouts, seed, results, latencies, sweep_rows, errors, started, table)


# -- the hard suite ------------------------------------------------------------------------------------
def _hard_row(k: int, layout, look: Look, score: PerceptionScore, truth: GroundTruth, settled_mm: float) -> dict:
    res = look.result
    return {
        "layout": k, "kind": layout.kind, "objects": layout.problem.num_objects, "walls": len(layout.problem.walls),
        "bars": layout.bars, "pressed": layout.pressed, "views": look.views, "unreachable_views": look.unreachable,
        "pose_exact": score.layout.exact, "identity_swaps": score.layout.swaps, "iou": score.layout.iou,
        "missing": score.layout.missing, **_new_figures(score),
        "latency_ms": round(look.latency_ms, 3), "frame_latency_ms": round(look.frame_latency_ms, 3),
        "timings_ms": {a: round(b, 3) for a, b in res.timings_ms.items()},
        "diagnostics": [d.kind.value + (" (blocking)" if d.blocking else "") for d in res.diagnostics],
        "settled_mm": round(settled_mm, 4), "wrong": _wrong(res, truth),
    }


def _settled_mm(layout, truth: GroundTruth) -> float:
    """How far settling moved the farthest body from where it was placed (mm)."""
    from npmo.calibration.continuous_pose import pose_error

    return max(pose_error(s, t.continuous, p)[0] for s, t, p in zip(layout.problem.shapes, truth.objects, layout.poses)) * 1e3


class _HardSweep:
    """Per noise scale, the hard figures pooled over layouts."""

    def __init__(self, scales: tuple[float, ...]):
        self.rows: dict[float, dict] = {s: {"objects": 0, "exact": 0, "found": 0, "iou": [], "pos": [], "yaw": [],
                                            "views": []} for s in scales}

    def add(self, s: float, score: PerceptionScore, views: int) -> None:
        row = self.rows[s]
        row["objects"] += score.layout.objects
        row["exact"] += score.layout.exact
        row["found"] += score.found
        row["iou"].append(score.layout.iou)
        row["pos"].extend(score.position_errors_m)
        row["yaw"].extend(score.yaw_errors_deg)
        row["views"].append(views)

    def figures(self) -> list[dict]:
        return [{"noise_scale": s, "recall": row["found"] / max(row["objects"], 1),
                 "pose_exact": row["exact"] / max(row["objects"], 1), "iou_mean": float(np.mean(row["iou"])),
                 "position_error_mm": spread(row["pos"], 1e3), "yaw_error_deg": spread(row["yaw"]),
                 "views_per_look_mean": float(np.mean(row["views"])), "layouts": len(row["iou"])}
                for s, row in self.rows.items() if row["iou"]]


def _by_kind(results: list[dict], errors: dict[str, tuple[list[float], list[float]]]) -> dict:
    out = {}
    for kind in KINDS:
        rows = [r for r in results if r["kind"] == kind]
        if not rows:
            continue
        objects = sum(r["objects"] for r in rows)
        out[kind] = {"layouts": len(rows), "objects": objects, "recall": sum(r["found"] for r in rows) / objects,
                     "pose_exact": sum(r["pose_exact"] for r in rows) / objects,
                     "position_error_mm": spread(errors[kind][0], 1e3), "yaw_error_deg": spread(errors[kind][1]),
                     "unsure_splits": sum(r["unsure_splits"] for r in rows),
                     "identity_swaps": sum(r["identity_swaps"] for r in rows),
                     "views_per_look_mean": float(np.mean([r["views"] for r in rows]))}
    return out


def _score(layout, look: Look, truth: GroundTruth) -> PerceptionScore:
    return score_result(layout.problem, look.result, truth.poses, [o.continuous for o in truth.objects])


class _BenchClock:
    """Wall seconds the bench spends per part (what dominates its run time)."""

    def __init__(self) -> None:
        self.parts: dict[str, float] = {}
        self.last = time.perf_counter()

    def lap(self, part: str) -> None:
        now = time.perf_counter()
        self.parts[part] = self.parts.get(part, 0.0) + now - self.last
        self.last = now


def _looks(perceiver: Perceiver, views: BenchViews, layout, truth: GroundTruth, rng_key: list[int],
           sweeper: _HardSweep | None, clock: _BenchClock) -> tuple[Look, PerceptionScore]:
    """The layout's fused look at the SR300-like noise, scored, then the sweep's looks (if any)."""
    look = take_look(perceiver, views, DepthNoise(), np.random.default_rng(rng_key + [1]))
    score = _score(layout, look, truth)
    clock.lap("look")
    if sweeper is None:
        return look, score
    for s in sweeper.rows:
        swept = look if s == 1.0 else take_look(perceiver, views, scaled_noise(s), np.random.default_rng(rng_key + [2]))
        sweeper.add(s, score if s == 1.0 else _score(layout, swept, truth), swept.views)
    clock.lap("sweep")
    return look, score


def run_hard_suite(layouts: int, seed: int, sweep: bool = True, progress: Progress = None, color: bool = True,
                   table: str = "laminate") -> dict:
    """The hard suite (see the module) on ``table``: one fused look per layout at the SR300-like noise,
    and a sweep."""
    from npmo.calibration.robot_model import ToolDownIK

    started, clock = time.perf_counter(), _BenchClock()
    results: list[dict] = []
    latencies, frame_latencies = [], []
    errors: dict[str, tuple[list[float], list[float]]] = {kind: ([], []) for kind in KINDS}
    sweeper = _HardSweep(HARD_NOISE_SCALES if sweep else ())
    sigmas: list[tuple[float, float] | None] = []  # per error, in KINDS order as pooled below
    by_kind_sigmas: dict[str, list[tuple[float, float] | None]] = {kind: [] for kind in KINDS}
    by_kind_radii: dict[str, list[float]] = {kind: [] for kind in KINDS}
    cam_pose: CameraPoseFromArm | None = None
    ik: ToolDownIK | None = None
    scene_cfg, perception_cfg = table_scene(table)
    for k in range(layouts):
        layout = hard_layout(seed, k, scene_cfg)
        clock.lap("layouts")
        cell = SimWorkcell.build(layout.problem, config=scene_cfg)
        cell.place_objects(layout.poses, settle_s=SETTLE_S)
        truth = cell.ground_truth()
        if cam_pose is None:
            cam_pose, ik = CameraPoseFromArm(cell.config.T_tool0_camera), ToolDownIK(cell.tool)
        assert ik is not None
        clock.lap("simulation")
        perceiver = Perceiver(layout.problem, cell.workspace, perception_cfg)
        clock.lap("perceiver_setup")
        with BenchViews(cell, cam_pose, ik, color=color, seed=seed * 1000 + k) as views:
            if k == 0:
                take_look(perceiver, views, DepthNoise(), np.random.default_rng([seed, k, 9]))  # warm caches
                clock.lap("warm_up")
            swept = sweeper if k % HARD_SWEEP_STRIDE == 0 else None
            look, score = _looks(perceiver, views, layout, truth, [seed, k], swept, clock)
        latencies.append(look.latency_ms)
        frame_latencies.append(look.frame_latency_ms)
        errors[layout.kind][0].extend(score.position_errors_m)
        errors[layout.kind][1].extend(score.yaw_errors_deg)
        by_kind_sigmas[layout.kind].extend(score.sigmas)
        by_kind_radii[layout.kind].extend(score.radii_m)
        results.append(_hard_row(k, layout, look, score, truth, _settled_mm(layout, truth)))
        if progress:
            progress(results[-1])
    pos = [e for kind in KINDS for e in errors[kind][0]]
    yaw = [e for kind in KINDS for e in errors[kind][1]]
    sigmas = [q for kind in KINDS for q in by_kind_sigmas[kind]]
    return {
        "suite": "hard", "table": table, "layouts": layouts, "color": color, **_pooled(results, latencies),
        "position_error_mm": spread(pos, 1e3), "yaw_error_deg": spread(yaw),
        "sigma_calibration": sigma_calibration(pos, yaw, sigmas, [r for kind in KINDS for r in by_kind_radii[kind]]),
        "frame_latency_ms_median": float(np.median(frame_latencies)) if frame_latencies else 0.0,
        "unreachable_views": sum(r["unreachable_views"] for r in results),
        "kinds": _by_kind(results, errors), "noise_sweep": sweeper.figures(),
        "sweep_layouts": len(range(0, layouts, HARD_SWEEP_STRIDE)) if sweeper.rows else 0,
        # look and sweep: rendering (views from above, first asked) and perception together
        "bench_time_s": {part: round(v, 1) for part, v in clock.parts.items()},
        **_environment(seed, started), "results": results,
    }


# bounding radii (mm) of the body-size classes the yaw calibration is split by: 1 x 1 to 1 x 3
# tiles and 2 x 2 squares; up to a 4 x 8 tile; larger
SIZE_CLASSES_MM = (("small", 0.0, 8.0), ("medium", 8.0, 20.0), ("large", 20.0, math.inf))


def sigma_calibration(pos: list[float], yaw: list[float], sigmas: list[tuple[float, float] | None],
                      radii_m: list[float] | None = None) -> dict:
    """How honest the estimates' sigmas are: the share of errors beyond two of them, as fitted and
    with the floor DONE takes them to have at least (``perception.pose_sigma_floor_mm``, ``_deg``:
    the defaults; for yaw, the floor of each body's size, ``SigmaFloor.yaw_floor_deg``); and the
    yaw figures per body size (``SIZE_CLASSES_MM``), given the bodies' radii."""
    settings = PerceptionSettings()
    floor = SigmaFloor.of(settings)
    xy = [None if q is None else q[0] for q in sigmas]
    turn = [None if q is None else q[1] for q in sigmas]
    radii = list(radii_m) if radii_m is not None and len(radii_m) == len(yaw) else [0.0] * len(yaw)

    def share(v: float | None) -> float | None:
        return None if v is None else round(v, 4)

    def with_size_floor(rows: list[int]) -> list[float | None]:
        return [None if (t := turn[k]) is None else math.hypot(t, floor.yaw_floor_deg(radii[k])) for k in rows]

    out: dict = {"floor_mm": settings.pose_sigma_floor_mm, "floor_deg": settings.pose_sigma_floor_deg,
                 "position_beyond_2_sigma": share(beyond_two_sigmas(pos, xy)),
                 "position_beyond_2_sigma_with_floor": share(beyond_two_sigmas(pos, xy, floor.position_m)),
                 "yaw_beyond_2_sigma": share(beyond_two_sigmas(yaw, turn)),
                 "yaw_beyond_2_sigma_with_floor": share(beyond_two_sigmas(yaw, turn, floor.yaw_deg)),
                 "yaw_beyond_2_sigma_with_size_floor": share(beyond_two_sigmas(yaw, with_size_floor(list(range(len(yaw))))))}
    if radii_m is not None:
        by_size = {}
        for name, lo, hi in SIZE_CLASSES_MM:
            rows = [k for k, r in enumerate(radii) if lo <= r * 1e3 < hi]
            errors = [yaw[k] for k in rows]
            by_size[name] = {"count": len(rows), "yaw_error_deg": spread(errors),
                             "yaw_beyond_2_sigma_with_floor": share(beyond_two_sigmas(errors, [turn[k] for k in rows],
                                                                                      floor.yaw_deg)),
                             "yaw_beyond_2_sigma_with_size_floor": share(beyond_two_sigmas(errors, with_size_floor(rows)))}
        out["yaw_by_size"] = by_size
    return out


def _calibration_line(c: dict) -> str:
    def pct(v: float | None) -> str:
        return "-" if v is None else f"{v * 100:.1f} %"

    line = (f"errors beyond 2 sigma                position {pct(c['position_beyond_2_sigma'])}, yaw "
            f"{pct(c['yaw_beyond_2_sigma'])}; with DONE's floor ({c['floor_mm']:g} mm, {c['floor_deg']:g} deg) "
            f"{pct(c['position_beyond_2_sigma_with_floor'])}, {pct(c['yaw_beyond_2_sigma_with_floor'])}; "
            f"yaw with the body-size floor {pct(c.get('yaw_beyond_2_sigma_with_size_floor'))}")
    for name, row in c.get("yaw_by_size", {}).items():
        e = row["yaw_error_deg"]
        line += (f"\n  yaw of {name} bodies ({row['count']}): p95 {e['p95'] if e['p95'] is not None else '-'} deg, "
                 f"beyond 2 sigma with the floor {pct(row['yaw_beyond_2_sigma_with_floor'])}, with the body-size "
                 f"floor {pct(row['yaw_beyond_2_sigma_with_size_floor'])}")
    return line


# -- output ----------------------------------------------------------------------------------------------
def _spread_line(label: str, s: dict, unit: str, goal: str) -> str:
    if s["median"] is None:
        return f"{label:<37}   (none found)"
    return f"{label:<37}{s['median']:7.3f} {unit}  p95 {s['p95']:.3f}, max {s['max']:.3f}   goal {goal}"


def format_perception_bench(r: dict) -> str:
    if r.get("suite") == "hard":
        return format_hard_suite(r)
    lines = [
        f"perception on {r['layouts']} generated layouts ({r['objects']} objects, seed {r['seed']}, {r['table']} table), "
        f"noisy depth from home, "
        f"load average {r['load_average'][0]:.2f}",
        f"pose exact (cell and rotation bin)   {r['pose_exact'] * 100:7.2f} %   goal >= 98 %",
        f"occupancy IoU, mean                  {r['iou_mean']:7.4f}     goal >= 0.97",
        f"identity swaps (distinct shapes)     {r['identity_swaps']:7d}     goal 0",
        f"objects missing                      {r['missing']:7d}",
        f"latency per 640 x 480 frame, median  {r['latency_ms_median']:7.2f} ms  goal <= 15 ms (p90 {r['latency_ms_p90']:.1f} ms)",
    ]
    for row in r["noise_sweep"]:
        lines.append(f"  noise x{row['noise_scale']:<4g} pose exact {row['pose_exact'] * 100:6.2f} %  IoU {row['iou_mean']:.4f}")
    return "\n".join(lines)


def format_hard_suite(r: dict) -> str:
    kinds = ", ".join(f"{v['layouts']} {k}" for k, v in r["kinds"].items())
    lines = [
        f"perception, hard suite: {r['layouts']} layouts ({kinds}; {r['objects']} objects, seed {r['seed']}, "
        f"{r['table']} table), "
        f"{'RGB-D' if r['color'] else 'depth only'}, load average {r['load_average'][0]:.2f}, {r['runtime_s']:.0f} s",
        f"recall (objects found / present)     {r['recall'] * 100:7.2f} %   goal 100 %",
        f"pose exact (nearest grid pose)       {r['pose_exact'] * 100:7.2f} %   goal >= 99.5 %",
        f"  away from rounding boundaries      {r['pose_exact_clear'] * 100:7.2f} %   ({r['near_boundary']} objects lie within "
        f"{BOUNDARY_MARGIN_M * 1e3:g} mm or {BOUNDARY_MARGIN_DEG:g} deg of one)",
        _spread_line("position error", r["position_error_mm"], "mm", "median <= 0.5, p95 <= 1.5"),
        _spread_line("yaw error", r["yaw_error_deg"], "deg", "median <= 0.5, p95 <= 2"),
        _calibration_line(r["sigma_calibration"]),
        f"objects without a sub-cell pose      {r['no_continuous']:7d}     (scored on their grid pose)",
        f"unsure splits left blocking          {r['unsure_splits']:7d}     goal 0",
        f"identity swaps                       {r['identity_swaps']:7d}     goal 0",
        f"views per look, mean                 {r['views_per_look_mean']:7.2f}     ({r['unreachable_views']} asked for out of reach)",
        f"latency per fused look, median       {r['latency_ms_median']:7.2f} ms  goal <= 40 ms (home frame alone "
        f"{r['frame_latency_ms_median']:.1f} ms)",
        "  stages, median ms: " + ", ".join(f"{k} {v:.1f}" for k, v in r["timings_ms_median"].items()),
    ]
    for kind, v in r["kinds"].items():
        lines.append(f"  {kind:<8} recall {v['recall'] * 100:6.2f} %  exact {v['pose_exact'] * 100:6.2f} %  "
                     f"position median {v['position_error_mm']['median']} mm  unsure {v['unsure_splits']}")
    if r["noise_sweep"]:
        lines.append(f"  noise sweep on {r['sweep_layouts']} of the layouts (one in {HARD_SWEEP_STRIDE}):")
    for row in r["noise_sweep"]:
        lines.append(f"  noise x{row['noise_scale']:<4g} recall {row['recall'] * 100:6.2f} %  pose exact "
                     f"{row['pose_exact'] * 100:6.2f} %  position median {row['position_error_mm']['median']} mm")
    return "\n".join(lines)


def plot_noise_sweep(r: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = r["noise_sweep"]
    xs = [row["noise_scale"] for row in rows]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(xs, [row["pose_exact"] * 100 for row in rows], "o-", label="pose exact (%)")
    ax.plot(xs, [row["iou_mean"] * 100 for row in rows], "s--", label="occupancy IoU (x100)")
    if rows and "recall" in rows[0]:
        ax.plot(xs, [row["recall"] * 100 for row in rows], "^:", label="recall (%)")
    ax.set_xlabel("depth noise (x the SR300-like model's sigma and dropout)")
    ax.set_ylabel("%")
    ax.set_title(f"perception vs noise ({r.get('suite', 'standard')}, {r['layouts']} layouts, seed {r['seed']})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_new_figure(fig, path, dpi=120)

