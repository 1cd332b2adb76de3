"""A dry run in the MuJoCo workcell: the scenario's initial layout on the simulated table, the
same cycle a real workcell runs, and the ground truth read back at the end.

``run_sim_session(problem, config)`` builds the workcell and the simulated arm and depth camera,
has :func:`~npmo.runtime.assembly.assemble_cycle` add the perceiver and the config's planner,
runs :class:`~npmo.runtime.cycle.RearrangementCycle` (recording to rerun when asked) and checks
the result against the simulation itself, twice: to the cell (every object's footprint, read from
MuJoCo, is a target footprint of its shape: ``at_target``) and on the continuous pose (every
object upright on the table with its body centre and yaw, read from MuJoCo, within the config's
target tolerance of a target of its shape: ``within_tolerance``, the scene's success). Identical
shapes may trade places, since nobody can tell them apart.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose, pose_error
from npmo.calibration.tool import ToolSpec

from npmo.drivers.interfaces import Arm, DepthCamera
from npmo.logs import session_logging
from npmo.policies.footprint import footprint_cells
from npmo.policies.problem import Problem
from npmo.sim_backend.depth_noise import DepthNoise
from npmo.sim_backend.sim_arm import SimArm, SimArmConfig
from npmo.sim_backend.scene import SceneConfig
from npmo.sim_backend.sim_camera import SimDepthCamera
from npmo.sim_backend.workcell import ObjectTruth, SimWorkcell

from .assembly import Backends, assemble_cycle
from .config import ConfigError, RuntimeConfig, SimSettings
from .cycle import RearrangementCycle, SessionResult
from .fault_injection import Fault, FaultyArm, FaultyCamera, FaultyPlanner
from .path_check import PathChecker
from .target_check import TargetCheck, Tolerance, target_error

log = logging.getLogger("npmo.sim_session")


def release_freed_memory() -> None:
    """Hand the heap a session freed back to the system (glibc's ``malloc_trim``; elsewhere nothing).
    A recorded session frees most of what rerun's native threads allocated, but into glibc's
    per-thread arenas, which keep it: a process running session after session (bench soak, a
    workcell service) grew by its fragments without this."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        if libc is not None and hasattr(libc, "malloc_trim"):
            libc.malloc_trim(0)
    except OSError:
        pass


@dataclass
class SimSessionResult:
    session: SessionResult
    at_target: bool  # ground truth: every object on a target footprint of its shape (to the cell)
    off_target: list[str]  # objects that are not
    build_seconds: float
    sim_seconds: float  # simulated time the session took
    truth: TargetCheck | None = None  # ground truth: each object's continuous distance from its target
    off_table: list[str] = field(default_factory=list)  # ground truth: objects not upright on the table in the grid
    off_table_why: dict[str, str] = field(default_factory=dict)  # name -> tipped, outside the grid, lifted
    faults_struck: list[str] = field(default_factory=list)  # the injected faults (sim.faults) that struck, in order

    @property
    def within_tolerance(self) -> bool:
        """Ground truth: every object upright on the table within the tolerance of a target of its shape."""
        return self.truth is not None and self.truth.done and not self.off_table

    def not_within(self) -> list[str]:
        """Ground truth: why each object that is not within the tolerance is not, one clause each."""
        out = [f"{name} is not upright on the table" + (f" ({why})" if (why := self.off_table_why.get(name)) else "")
               for name in self.off_table]
        if self.truth is not None:
            out += [e.why_not(self.truth.tolerance) for e in self.truth.errors
                    if not e.within(self.truth.tolerance) and e.name not in self.off_table]
        return out

    def to_json(self) -> dict:
        errors: list[dict[str, Any]] | None = None
        if self.truth is not None:
            errors = [{**e, "on_table": e["name"] not in self.off_table, "off_table_why": self.off_table_why.get(e["name"], "")}
                      for e in self.truth.to_json()]
        return {**self.session.to_json(), "ground_truth_at_target": self.at_target, "off_target": self.off_target,
                "ground_truth_within_tolerance": self.within_tolerance, "ground_truth_errors": errors,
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


def ground_truth_errors(problem: Problem, truth: Sequence[ObjectTruth], cell_size: float,
                        tolerance: Tolerance) -> TargetCheck:
    """Each object as MuJoCo has it (its continuous pose) against a target of its shape: identical
    shapes are matched to their targets by least error, since they may trade places."""
    targets = twin_targets(problem, [t.continuous for t in truth], cell_size)
    errors = []
    for i, t in enumerate(truth):
        error = target_error(problem, i, t.pose, t.continuous, cell_size, target=targets[i])
        shape = problem.shapes[i]  # on the target's cells at any turn that covers them (a symmetric body)
        on_cells = sorted(footprint_cells(shape, *t.pose)) == sorted(footprint_cells(shape, *targets[i]))
        errors.append(replace(error, on_target_cell=on_cells))
    return TargetCheck(tuple(errors), tolerance)


def twin_targets(problem: Problem, poses: Sequence[ContinuousPose], cell_size: float) -> list[tuple[int, int, int]]:
    """Per object the target it is nearest among those of its twins (each target taken once; an
    object without a twin keeps its own). Twins are identical shapes of one colour: nobody, camera
    or person, can tell them apart, so which of them stands on which of their targets does not
    matter. Identical shapes of different colours keep their own targets."""
    from scipy.optimize import linear_sum_assignment

    groups: dict[tuple, list[int]] = {}
    for i, shape in enumerate(problem.shapes):
        groups.setdefault((tuple(sorted(map(tuple, shape))), problem.colors[i]), []).append(i)
    out = [_grid_pose(t) for t in problem.target]
    for members in groups.values():
        if len(members) < 2:
            continue

        def cost(i: int, j: int) -> float:
            shape = problem.shapes[i]
            x, y, r = (int(v) for v in problem.target[j])
            position, yaw = pose_error(shape, poses[i], of_grid_pose(shape, (x, y, r), cell_size))
            return position + 1e-4 * yaw  # metres; a degree weighs as 0.1 mm (a tie-break between turns)

        rows, cols = linear_sum_assignment(np.array([[cost(i, j) for j in members] for i in members]))
        for r_, c_ in zip(rows, cols):
            out[members[r_]] = _grid_pose(problem.target[members[c_]])
    return out


def _grid_pose(p: Sequence[int]) -> tuple[int, int, int]:
    return (int(p[0]), int(p[1]), int(p[2]))


def scene_config(sim: SimSettings) -> SceneConfig:
    """The simulated workcell's physics for the config's ``sim.table``."""
    return SceneConfig.laminate_tiles() if sim.table == "laminate" else SceneConfig()


def run_sim_session(problem: Problem, config: RuntimeConfig, record: str | None = None,
                    status: Callable[[str], None] | None = None, seed: int = 0,
                    session_info: dict | None = None, record_frames: str | None = None,
                    live_viewer: bool = False) -> SimSessionResult:
    """One dry run from ``problem``'s initial layout to its target (or a fault), recorded to the
    rerun file ``record`` when given, and every depth frame the cycle reads to the frame recording
    ``record_frames`` (a new ``NAME.frames`` directory) when given; an existing path is refused
    before any work. ``live_viewer``: a native rerun viewer shows the recording as it is written."""
    import time

    from npmo.drivers.frame_file import FrameFileWriter, RecordingDepthCamera, check_new_recording

    from .recording import SessionRecorder

    if record_frames is not None:
        check_new_recording(record_frames)
    t0 = time.perf_counter()
    scene_cfg = scene_config(config.sim_section())
    problem_text = scene_cfg.rod_clearance_problem(ToolSpec(), config.motion.press_depth_m)
    if problem_text:
        raise ConfigError(f"sim.table: {problem_text}")
    cell = SimWorkcell.build(problem, config=scene_cfg)
    cell.settle(0.2)
    recorder = None
    if record is not None:
        info = {"backend": "sim", "objects": problem.num_objects, "planner": config.planner.name,
                "config": config.source, **(session_info or {}), "settings": config.to_dict()}
        recorder = SessionRecorder(record, session_info=info, T_base_grid=cell.workspace.T_base_grid,
                                   cell_size=cell.workspace.cell_size, grid_size=cell.workspace.grid_size,
                                   objects=problem.named_colors(), object_height_m=cell.config.object_height,
                                   live_viewer=live_viewer)
    sim = config.sim_section()
    arm = SimArm(cell, limits=config.safety, config=SimArmConfig(realtime=sim.realtime))
    noise = DepthNoise(enabled=sim.depth_noise)
    camera: DepthCamera = SimDepthCamera(cell, noise, seed=sim.camera_seed)
    if record_frames is not None:  # the noise model's depth unit: its frames are recorded exactly
        writer = FrameFileWriter(record_frames, camera.intrinsics, noise.depth_unit_m,
                                 {"model": "MuJoCo wrist_camera", "serial": None, "source": "sim",
                                  "depth_noise": noise.enabled, "timestamp_domain": "sim_time"})
        camera = RecordingDepthCamera(camera, writer, pose_of_tcp=lambda: arm.state().T_base_tcp)
    faults = [Fault(f.kind, f.at, f.count) for f in sim.faults]
    cycle_arm: Arm = arm
    if faults:  # on purpose: the seams a real workcell fails at (npmo bench faults)
        camera, cycle_arm = FaultyCamera(camera, faults), FaultyArm(arm, faults, cell)
    backends = Backends(arm=cycle_arm, camera=camera, workspace=cell.workspace, T_tool0_camera=cell.config.T_tool0_camera,
                        checker=PathChecker(config.safety, cell.tool), object_height=cell.config.object_height,
                        wall_height=cell.config.wall_height)
    parts = assemble_cycle(problem, backends, config, recorder, seed=seed)
    if faults:
        parts.planner = FaultyPlanner(parts.planner, faults)
    build_s = time.perf_counter() - t0
    sim_t0 = cell.time
    try:
        with session_logging(record, recorder):
            log.info("sim session: %d objects, planner %s, config %s, recording %s", problem.num_objects,
                     config.planner.name, config.source, record)
            session = RearrangementCycle(parts, config, status=status).run()
            log.info("sim session ended %s after %d pushes: %s", session.outcome.value, session.pushes, session.reason)
    finally:
        arm.close()
        camera.close()
        if recorder is not None:
            recorder.close()
        release_freed_memory()
    cell.settle(0.2)
    ok, off = ground_truth_at_target(cell, problem)
    truth = cell.ground_truth().objects
    errors = ground_truth_errors(problem, truth, cell.workspace.cell_size, Tolerance.of(config.perception))
    off_table = [problem.names[i] for i, t in enumerate(truth) if not t.on_table]
    why = {problem.names[i]: t.why_off_table for i, t in enumerate(truth) if not t.on_table}
    struck = [k for seam in (camera, cycle_arm, parts.planner) if isinstance(seam, (FaultyCamera, FaultyArm, FaultyPlanner))
              for k in seam.seam.struck]
    return SimSessionResult(session, ok, off, build_s, cell.time - sim_t0, errors, off_table, why, struck)
