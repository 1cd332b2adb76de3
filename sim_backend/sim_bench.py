"""``npmo bench sim``: physics rate, depth rate, scene build time and path tracking of the workcell."""

from __future__ import annotations

import os
import time

import mujoco
import numpy as np

from npmo.calibration.robot_model import pad_target
from npmo.drivers import Waypoint
from npmo.policies.generator import generate_problem

from .depth_noise import DepthNoise
from .sim_arm import SimArm
from .sim_camera import SimDepthCamera
from .workcell import SimWorkcell


def run_sim_bench(objects: int = 20, seed: int = 0, physics_seconds: float = 5.0, frames: int = 60) -> dict:
    problem = generate_problem(objects, np.random.default_rng([seed, objects, 0]))
    SimWorkcell.build(problem)  # warm the URDF conversion cache
    t0 = time.perf_counter()
    cell = SimWorkcell.build(problem)
    build_s = time.perf_counter() - t0

    # physics alone, arm holding its pose, objects resting
    steps = int(physics_seconds / cell.model.opt.timestep)
    t0 = time.perf_counter()
    cell.settle(physics_seconds)
    physics_rtf = physics_seconds / (time.perf_counter() - t0)

    # depth rendering at 640 x 480, clean and with the noise model, and RGB-D (colour aligned, noisy)
    fps = {}
    for name, noise, color in (("clean", DepthNoise(enabled=False), False), ("noisy", DepthNoise(), False),
                               ("rgbd", DepthNoise(), True)):
        with SimDepthCamera(cell, noise=noise, color=color) as cam:
            cam.read()
            t0 = time.perf_counter()
            for _ in range(frames):
                cam.read()
            fps[name] = frames / (time.perf_counter() - t0)

    # a 20 cm line at 0.1 m/s in free air, tool down, with streaming IK every tick
    with SimArm(cell) as arm:
        p = arm.state().T_base_tcp[:3, 3]
        start = np.array([0.27, -0.10, 0.10])
        arm.move_path([Waypoint(pad_target(start), 0.1, 0.5)])
        t_sim0 = cell.time
        t0 = time.perf_counter()
        line = arm.move_path([Waypoint(pad_target(start + (0.0, 0.20, 0.0)), 0.1, 0.5)])
        control_rtf = (cell.time - t_sim0) / (time.perf_counter() - t0)
    return {
        "objects": objects,
        "seed": seed,
        "realtime_factor": physics_rtf,
        "realtime_factor_with_control": control_rtf,
        "physics_steps": steps,
        "depth_fps": fps["clean"],
        "depth_fps_noisy": fps["noisy"],
        "rgbd_fps": fps["rgbd"],
        "scene_build_seconds": build_s,
        "tracking_rms_m": line.tracking_rms_m,
        "tracking_outcome": line.outcome.value,
        "mujoco": mujoco.__version__,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "load_average": list(os.getloadavg()),
        "start_pad_position": p.tolist(),
    }


def format_sim_bench(r: dict) -> str:
    return "\n".join([
        f"simulated workcell, {r['objects']} objects (seed {r['seed']}), load average {r['load_average'][0]:.2f}",
        f"physics real-time factor (rendering off)    {r['realtime_factor']:8.1f} x   goal >= 10 x",
        f"real-time factor with 500 Hz IK streaming   {r['realtime_factor_with_control']:8.1f} x",
        f"depth 640 x 480, clean / with noise         {r['depth_fps']:5.0f} / {r['depth_fps_noisy']:.0f} fps   goal >= 30 fps",
        f"RGB-D 640 x 480 (aligned colour), noisy     {r['rgbd_fps']:5.0f} fps",
        f"scene build (warm cache)                    {r['scene_build_seconds']:8.3f} s   goal <= 2 s",
        f"tracking, 20 cm line at 0.1 m/s (RMS)       {r['tracking_rms_m'] * 1000:8.3f} mm  goal <= 1 mm ({r['tracking_outcome']})",
    ])
