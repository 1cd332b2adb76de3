"""A dry run in the MuJoCo workcell: the scenario's initial layout on the simulated table, the
same cycle a real workcell runs, and the ground truth read back at the end.

``run_sim_session(problem, config)`` builds the workcell and the simulated arm and depth camera,
has :func:`~npmo.runtime.assembly.assemble_cycle` add the perceiver and the config's planner,
runs :class:`~npmo.runtime.cycle.RearrangementCycle` (recording to rerun when asked) and checks
the result against the simulation itself: a scene is solved when every object's footprint, read
from MuJoCo, is a target footprint of its shape (to the cell; identical shapes may trade places,
since nobody can tell them apart).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Callable

from npmo.drivers.interfaces import DepthCamera
from npmo.policies.footprint import footprint_cells
from npmo.policies.problem import Problem
from npmo.sim_backend.depth_noise import DepthNoise
from npmo.sim_backend.sim_arm import SimArm, SimArmConfig
from npmo.sim_backend.sim_camera import SimDepthCamera
from npmo.sim_backend.workcell import SimWorkcell

from .assembly import Backends, assemble_cycle
from .config import RuntimeConfig
from .cycle import RearrangementCycle, SessionResult
from .path_check import PathChecker


@dataclass
class SimSessionResult:
    session: SessionResult
    at_target: bool  # ground truth: every object on a target footprint of its shape
    off_target: list[str]  # objects that are not
    build_seconds: float
    sim_seconds: float  # simulated time the session took

    def to_json(self) -> dict:
        return {**self.session.to_json(), "ground_truth_at_target": self.at_target, "off_target": self.off_target,
                "build_seconds": round(self.build_seconds, 3), "sim_seconds": round(self.sim_seconds, 3)}


def ground_truth_at_target(cell: SimWorkcell, problem: Problem) -> tuple[bool, list[str]]:
    """Whether every object, as MuJoCo has it, covers a target footprint of its shape."""
    truth = cell.ground_truth().objects
    wanted = Counter((tuple(problem.shapes[i]), tuple(footprint_cells(problem.shapes[i], *problem.target[i])))
                     for i in range(problem.num_objects))
    off = []
    for i, t in enumerate(truth):
        key = (tuple(problem.shapes[i]), tuple(footprint_cells(problem.shapes[i], *t.pose)))
        if t.on_table and wanted[key] > 0:
            wanted[key] -= 1
        else:
            off.append(problem.names[i])
    return not off, off


def run_sim_session(problem: Problem, config: RuntimeConfig, record: str | None = None,
                    status: Callable[[str], None] | None = None, seed: int = 0,
                    session_info: dict | None = None, record_frames: str | None = None) -> SimSessionResult:
    """One dry run from ``problem``'s initial layout to its target (or a fault), recorded to the
    rerun file ``record`` when given, and every depth frame the cycle reads to the frame recording
    ``record_frames`` (a new ``NAME.frames`` directory) when given; an existing path is refused
    before any work."""
    import time

    from npmo.drivers.frame_file import FrameFileWriter, RecordingDepthCamera, check_new_recording

    from .recording import SessionRecorder

    if record_frames is not None:
        check_new_recording(record_frames)
    t0 = time.perf_counter()
    cell = SimWorkcell.build(problem)
    cell.settle(0.2)
    recorder = None
    if record is not None:
        info = {"backend": "sim", "objects": problem.num_objects, "planner": config.planner.name,
                "config": config.source, **(session_info or {}), "settings": config.to_dict()}
        recorder = SessionRecorder(record, session_info=info, T_base_grid=cell.workspace.T_base_grid,
                                   cell_size=cell.workspace.cell_size, grid_size=cell.workspace.grid_size)
    sim = config.sim_section()
    arm = SimArm(cell, limits=config.safety, config=SimArmConfig(realtime=sim.realtime))
    noise = DepthNoise(enabled=sim.depth_noise)
    camera: DepthCamera = SimDepthCamera(cell, noise, seed=sim.camera_seed)
    if record_frames is not None:  # the noise model's depth unit: its frames are recorded exactly
        writer = FrameFileWriter(record_frames, camera.intrinsics, noise.depth_unit_m,
                                 {"model": "MuJoCo wrist_camera", "serial": None, "source": "sim",
                                  "depth_noise": noise.enabled, "timestamp_domain": "sim_time"})
        camera = RecordingDepthCamera(camera, writer, pose_of_tcp=lambda: arm.state().T_base_tcp)
    backends = Backends(arm=arm, camera=camera, workspace=cell.workspace, T_tool0_camera=cell.config.T_tool0_camera,
                        checker=PathChecker(config.safety, cell.tool), object_height=cell.config.object_height,
                        wall_height=cell.config.wall_height)
    parts = assemble_cycle(problem, backends, config, recorder, seed=seed)
    build_s = time.perf_counter() - t0
    sim_t0 = cell.time
    try:
        session = RearrangementCycle(parts, config, status=status).run()
    finally:
        arm.close()
        camera.close()
        if recorder is not None:
            recorder.close()
    cell.settle(0.2)
    ok, off = ground_truth_at_target(cell, problem)
    return SimSessionResult(session, ok, off, build_s, cell.time - sim_t0)
