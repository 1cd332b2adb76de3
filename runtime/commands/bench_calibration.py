"""``npmo bench calibration``: hand-eye calibration in simulation, measured against the true mount."""

from __future__ import annotations

import argparse
import os
import sys

from npmo.configs import config_path

from ._common import UsageError, add_set_option, load_handeye_config, progress_bar, refuse_existing, seed, write_json

DEFAULT_CONFIG = config_path("calibration-sim.yaml")
GOALS = {"translation_error_mm": 1.0, "rotation_error_deg": 0.2, "views": 15, "seconds": 120.0}


def register(what) -> None:
    c = what.add_parser("calibration", help="hand-eye calibration in simulation: accuracy against the true mount",
                        description="Run the hand-eye procedure in the simulated workcell (noise on) and compare the "
                                    "calibrated camera mount and grid with the simulation's truth.")
    c.add_argument("--config", default=str(DEFAULT_CONFIG), metavar="FILE",
                   help=f"calibration configuration with a simulation section (default {DEFAULT_CONFIG.name})")
    add_set_option(c)
    c.add_argument("--seed", type=seed, default=None, help="override the simulation's and the view plan's seed")
    c.add_argument("--json", metavar="OUT", help="write the figures as JSON (never overwritten)")
    c.set_defaults(func=run_calibration_bench)


def run_calibration_bench(args: argparse.Namespace) -> int:
    import dataclasses

    from npmo.calibration.errors import CalibrationError
    from npmo.sim_backend.sim_calibration import run_sim_calibration

    refuse_existing(args.json)
    config = load_handeye_config(args.config, args.set)
    if config.simulation is None:
        raise UsageError(f"{args.config}: simulation: missing (the benchmark needs the simulated truth)")
    if args.seed is not None:
        config = dataclasses.replace(config, views=dataclasses.replace(config.views, seed=args.seed),
                                     simulation=dataclasses.replace(config.simulation, seed=args.seed))
    print("npmo bench calibration: planning and capturing in the simulated workcell ...", file=sys.stderr, flush=True)
    try:
        with progress_bar(config.views.count, "hand-eye views") as bar:
            run = run_sim_calibration(config, progress=lambda done, total, what: what != "moving" and bar.update(1))
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    result = bench_figures(run, config)
    print(format_calibration_bench(result))
    if args.json:
        write_json(args.json, result, indent=2)
        print(f"json: {args.json}")
    return 0


def bench_figures(run, config) -> dict:
    o = run.outcome
    s = o.solution
    sim = config.simulation
    return {
        "translation_error_mm": run.translation_error_mm,
        "rotation_error_deg": run.rotation_error_deg,
        "reprojection_px_median": s.reprojection_px_median,
        "views": s.views,
        "seconds": o.motion_seconds,
        "wall_seconds": o.wall_seconds,
        "views_planned": len(o.planned),
        "method": s.method,
        "methods_reprojection_rms_px": {m.name: (None if m.T_tool0_camera is None else m.reprojection_rms_px) for m in s.methods},
        "mount_std_translation_mm": s.translation_std_mm,
        "mount_std_rotation_deg": s.rotation_std_deg,
        "nominal_mount_error_mm": run.nominal_mount_error_mm,
        "nominal_mount_error_deg": run.nominal_mount_error_deg,
        "workspace_origin_error_mm": run.workspace_origin_error_mm,
        "workspace_yaw_error_deg": run.workspace_yaw_error_deg,
        "workspace_height_error_mm": run.workspace_height_error_mm,
        "per_view_rms_px": [v.rms_px for v in s.per_view],
        "noise": {"pixel_levels": sim.pixel_noise_levels, "joint_rad": sim.joint_noise_rad, "depth": sim.depth_noise},
        "seed": sim.seed,
        "config": config.path,
        "goals": GOALS,
        "goals_met": (run.translation_error_mm <= GOALS["translation_error_mm"] and run.rotation_error_deg <= GOALS["rotation_error_deg"]
                      and s.views <= GOALS["views"] and o.motion_seconds <= GOALS["seconds"]),
        "load_average": list(os.getloadavg()),
    }


def format_calibration_bench(r: dict) -> str:
    return "\n".join([
        f"hand-eye calibration in simulation (noise: {r['noise']['pixel_levels']:g} grey levels, {r['noise']['joint_rad']:g} rad "
        f"joints, depth {'on' if r['noise']['depth'] else 'off'}; seed {r['seed']})",
        f"mount translation error          {r['translation_error_mm']:8.3f} mm   goal <= 1 mm",
        f"mount rotation error             {r['rotation_error_deg']:8.4f} deg  goal <= 0.2 deg",
        f"reprojection error (median)      {r['reprojection_px_median']:8.3f} px",
        f"views used (planned)             {r['views']:8d} ({r['views_planned']})  goal <= 15",
        f"simulated motion                 {r['seconds']:8.1f} s    goal <= 120 s  ({r['wall_seconds']:.1f} s wall)",
        f"grid origin / yaw / height error {r['workspace_origin_error_mm']:8.3f} mm, {r['workspace_yaw_error_deg']:.4f} deg, "
        f"{r['workspace_height_error_mm']:+.3f} mm",
        f"nominal mount was off by         {r['nominal_mount_error_mm']:8.2f} mm, {r['nominal_mount_error_deg']:.2f} deg; "
        f"started from {r['method']}; all goals {'met' if r['goals_met'] else 'NOT met'}",
    ])
