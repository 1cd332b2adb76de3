"""``npmo bench perception``: poses, identities, occupancy IoU and latency on rendered, noisy depth.

Each layout is a generated instance (5-20 objects, seeded) built in the MuJoCo workcell with the
arm at home; the clean depth is rendered once and the SR300-like noise applied (seeded), so the
noise sweep re-uses the same renders at scaled noise. Perception gets the scenario (shapes,
walls, target) and the camera pose from the arm's joints (FK and the mount), never the truth;
it is scored against ``SimWorkcell.ground_truth()``. Latency is the wall time of ``perceive`` on
one thread, per 640 x 480 frame. It lives in the runtime, not in perception, because it needs the
simulator: perception itself imports none.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import numpy as np

from npmo.drivers.types import DepthFrame
from npmo.perception.camera_pose import CameraPoseFromArm
from npmo.perception.evaluation import score_layout
from npmo.perception.pipeline import Perceiver
from npmo.policies.generator import generate_problem
from npmo.policies.problem import Problem
from npmo.sim_backend.depth_noise import DepthNoise
from npmo.sim_backend.sim_camera import SimDepthCamera
from npmo.sim_backend.workcell import SimWorkcell

NOISE_SCALES = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)
MIN_OBJECTS, MAX_OBJECTS = 5, 20  # a layout's object count, drawn uniformly


def _noise(scale: float) -> DepthNoise:
    base = DepthNoise()
    if scale == 0:
        return DepthNoise(enabled=False)
    return replace(base, sigma_base_m=base.sigma_base_m * scale, sigma_per_m2=base.sigma_per_m2 * scale,
                   random_dropout=min(0.5, base.random_dropout * scale))


def _layout_row(k: int, n: int, problem: Problem, res, truth, latency: float, t_base_cam: np.ndarray,
                clean: DepthFrame) -> dict:
    """One layout's scores and diagnostics, as the JSON's ``results`` lists them."""
    sc = score_layout(problem, res.poses, truth)
    assert clean.T_base_camera is not None  # a simulated frame knows its pose
    return {
        "layout": k, "objects": n, "walls": len(problem.walls), "pose_exact": sc.exact,
        "identity_swaps": sc.swaps, "iou": sc.iou, "missing": sc.missing, "latency_ms": latency,
        "timings_ms": {a: round(b, 3) for a, b in res.timings_ms.items()},
        "diagnostics": [d.kind.value for d in res.diagnostics],
        "wrong": [{"object": i, "perceived": list(p) if p else None, "truth": list(t)}
                  for i, (p, t) in enumerate(zip(res.poses, truth)) if p is None or tuple(p) != tuple(t)],
        "camera_pose_error_m": float(np.abs(t_base_cam[:3, 3] - clean.T_base_camera[:3, 3]).max()),
    }


def _sweep_layout(sweep_rows: dict, seed: int, k: int, n: int, problem: Problem, perceiver: Perceiver, truth,
                  t_base_cam: np.ndarray, clean: DepthFrame) -> None:
    """Perceive layout ``k``'s clean render at each noise scale and add its scores to ``sweep_rows``."""
    for s in sweep_rows:
        frame_s = DepthFrame(_noise(s).apply(clean.depth, np.random.default_rng([seed, k, 2])), clean.intrinsics, clean.timestamp)
        r = perceiver.perceive(frame_s, t_base_cam)
        ss = score_layout(problem, r.poses, truth)
        row = sweep_rows[s]
        row["objects"] += n
        row["exact"] += ss.exact
        row["iou"].append(ss.iou)


def _summary(layouts: int, seed: int, results: list[dict], latencies: list[float], sweep_rows: dict) -> dict:
    objects = sum(r["objects"] for r in results)
    return {
        "layouts": layouts,
        "objects": objects,
        "pose_exact": sum(r["pose_exact"] for r in results) / max(objects, 1),
        "iou_mean": float(np.mean([r["iou"] for r in results])) if results else 0.0,
        "identity_swaps": sum(r["identity_swaps"] for r in results),
        "missing": sum(r["missing"] for r in results),
        "latency_ms_median": float(np.median(latencies)) if latencies else 0.0,
        "latency_ms_p90": float(np.percentile(latencies, 90)) if latencies else 0.0,
        "seed": seed,
        "noise_sweep": [{"noise_scale": s, "pose_exact": row["exact"] / max(row["objects"], 1),
                         "iou_mean": float(np.mean(row["iou"]))} for s, row in sweep_rows.items()],
        "load_average": list(os.getloadavg()),
        "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS")},
        "results": results,
    }


def run_perception_bench(layouts: int, seed: int, sweep: bool = True, progress=None) -> dict:
    results = []
    sweep_rows = {s: {"objects": 0, "exact": 0, "iou": []} for s in NOISE_SCALES} if sweep else {}
    cam_pose = None
    latencies = []
    for k in range(layouts):
        rng = np.random.default_rng([seed, k])
        n = int(rng.integers(MIN_OBJECTS, MAX_OBJECTS + 1))
        problem = generate_problem(n, rng)
        cell = SimWorkcell.build(problem)
        if cam_pose is None:
            cam_pose = CameraPoseFromArm(cell.config.T_tool0_camera)
        with SimDepthCamera(cell, noise=DepthNoise(enabled=False)) as cam:
            clean = cam.read()
        truth = cell.ground_truth().poses
        t_base_cam = cam_pose(cell.index.arm_q(cell.data))
        perceiver = Perceiver(problem, cell.workspace)
        noise_rng = np.random.default_rng([seed, k, 1])
        frame = DepthFrame(DepthNoise().apply(clean.depth, noise_rng), clean.intrinsics, clean.timestamp)
        if k == 0:
            perceiver.perceive(frame, t_base_cam)  # warm caches and lazy imports
        t0 = time.perf_counter()
        res = perceiver.perceive(frame, t_base_cam)
        latency = (time.perf_counter() - t0) * 1e3
        latencies.append(latency)
        results.append(_layout_row(k, n, problem, res, truth, latency, t_base_cam, clean))
        _sweep_layout(sweep_rows, seed, k, n, problem, perceiver, truth, t_base_cam, clean)
        if progress:
            progress(results[-1])
    return _summary(layouts, seed, results, latencies, sweep_rows)


def format_perception_bench(r: dict) -> str:
    lines = [
        f"perception on {r['layouts']} generated layouts ({r['objects']} objects, seed {r['seed']}), noisy depth from home, "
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


def plot_noise_sweep(r: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [row["noise_scale"] for row in r["noise_sweep"]]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(xs, [row["pose_exact"] * 100 for row in r["noise_sweep"]], "o-", label="pose exact (%)")
    ax.plot(xs, [row["iou_mean"] * 100 for row in r["noise_sweep"]], "s--", label="occupancy IoU (x100)")
    ax.set_xlabel("depth noise (x the SR300-like model's sigma and dropout)")
    ax.set_ylabel("%")
    ax.set_title(f"perception vs noise ({r['layouts']} layouts, seed {r['seed']})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
