"""The real workcell: the UR3 over ur-rtde, the wrist depth camera, the calibration, and the same
cycle the dry run runs.

``open_workcell(config)`` builds the backends from a validated ``backend: ur3`` config and its
calibration file without touching the network; ``Workcell.connect()`` connects (every call
under a watchdog) and ``Workcell.report()`` says what was found. ``cycle_parts`` hands the
workcell's backends to :func:`~npmo.runtime.assembly.assemble_cycle`, as
:mod:`~npmo.runtime.sim_session` does MuJoCo's, so both run one loop. Nothing here imports the
simulator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from npmo.calibration.calibration_file import Calibration
from npmo.calibration.tool import ToolSpec
from npmo.calibration.workspace import Workspace
from npmo.drivers.interfaces import DepthCamera
from npmo.drivers.types import ArmState, Waypoint
from npmo.drivers.ur_rtde_arm import URArm, URSettings
from npmo.policies.problem import Problem

from .assembly import Backends, assemble_cycle
from .config import ConfigError, RuntimeConfig
from .cycle import CycleParts
from .path_check import PathChecker
from .push_path import home_path
from .recording import SessionRecorder
from .workcell_config import load_workcell_calibration


def tool_for(config: RuntimeConfig) -> ToolSpec:
    """The tool the IK checks use: the simulated tool's shape with the configured pad offset."""
    x, y, z = config.robot_section().tcp_offset_m
    if abs(x) > 1e-9 or abs(y) > 1e-9:
        raise ConfigError(f"{config.source}: robot.tcp_offset_m: the pad must lie on the flange's axis "
                          f"(x = y = 0; got {x}, {y}): the reachability model knows only a straight tool")
    return ToolSpec(rod_length=float(z))


def make_arm(config: RuntimeConfig, checker: PathChecker, client_log_path: str | None = None) -> URArm:
    r = config.robot_section()
    offset = np.eye(4)
    offset[:3, 3] = r.tcp_offset_m

    def reachable(waypoints: list[Waypoint], state: ArmState) -> None:
        checker.check(waypoints, state.T_base_tcp, state.q)

    settings = URSettings(host=r.host, frequency_hz=r.rtde_frequency_hz, connect_timeout_s=r.connect_timeout_s,
                          command_timeout_s=r.command_timeout_s, move_timeout_margin_s=r.move_timeout_margin_s,
                          stale_state_s=r.stale_state_s, stop_deceleration=r.stop_deceleration, T_tool0_tcp=offset,
                          client_log_path=client_log_path)
    return URArm(settings, config.safety, path_check=reachable)


def make_camera(config: RuntimeConfig) -> DepthCamera:
    c = config.camera_section()
    if c.driver == "recorded":
        from npmo.drivers.recorded_camera import RecordedDepthCamera

        if c.recording is None:  # parse_config's cross-check refuses this already; a config built without it
            raise ConfigError(f"{config.source}: camera.recording: required for driver recorded (the frames directory)")
        return RecordedDepthCamera(c.recording, at_end="hold")
    from npmo.drivers.realsense_camera import RealSenseColorDepthCamera

    # Depth aligned to the colour camera: the hand-eye calibration located the colour camera's
    # optical frame, so the depth must be in that frame, with its intrinsics.
    device = RealSenseColorDepthCamera(serial=c.serial, width=c.width, height=c.height, fps=c.fps,
                                       frame_timeout_s=c.frame_timeout_s)
    return device.depth


@dataclass
class Workcell:
    config: RuntimeConfig
    calibration: Calibration
    tool: ToolSpec
    checker: PathChecker
    arm: URArm
    camera: DepthCamera
    connect_seconds: dict[str, float] = field(default_factory=dict)

    @property
    def workspace(self) -> Workspace:
        return self.calibration.workspace

    def connect(self) -> None:
        """Arm first, then camera; on any failure both are closed again (nothing half-open)."""
        try:  # BaseException: a Ctrl-C or a camera library's own error must not leave the arm connected
            t0 = time.perf_counter()
            self.arm.connect()
            self.connect_seconds.update(self.arm.connect_seconds)
            t1 = time.perf_counter()
            self.camera.connect()
            self.connect_seconds["camera"] = time.perf_counter() - t1
            self.connect_seconds["total"] = time.perf_counter() - t0
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        try:
            self.arm.close()
        finally:
            self.camera.close()

    def report(self) -> list[str]:
        """What was found, one fact per line (no motion): controller, safety, pose, camera, frame."""
        cfg = self.config
        robot, camera = cfg.robot_section(), cfg.camera_section()
        lines = [f"controller {robot.host}: PolyScope {self.arm.controller_info.get('polyscope', '?')}, "
                 f"robot mode {self.arm.controller_info.get('robot_mode', '?')}, "
                 f"safety {self.arm.controller_info.get('safety', '?')}"]
        state = self.arm.state()
        p = state.T_base_tcp[:3, 3]
        lines.append(f"arm: {state.mode.value}, safety {'ok' if state.safety.ok else state.safety}, pad at "
                     f"({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m, joints "
                     f"[{', '.join(f'{v:+.2f}' for v in state.q)}] rad, script "
                     f"{'running' if self.arm.program_running() else 'NOT running'}")
        inside = cfg.safety.inside_box(p)
        lines.append(f"pad {'inside' if inside else 'OUTSIDE'} the workspace box {list(cfg.safety.workspace_min)}.."
                     f"{list(cfg.safety.workspace_max)} m")
        frame = self.camera.peek()  # a recording is not advanced by a report
        if frame is None:  # a live camera: its next frame
            frame = self.camera.read()
        k = frame.intrinsics
        valid = frame.depth > 0
        median = float(np.median(frame.depth[valid])) if valid.any() else float("nan")
        lines.append(f"camera {camera.driver} {camera.serial or camera.recording or ''}: "
                     f"{k.width} x {k.height}, fx {k.fx:.1f} fy {k.fy:.1f}, {100 * valid.mean():.1f} % valid depth, "
                     f"median {median:.3f} m")
        seconds = ", ".join(f"{name} {s:.2f} s" for name, s in self.connect_seconds.items())
        lines.append(f"connected in: {seconds}")
        lines.append(f"calibration {self.calibration.path}: created {self.calibration.created:%Y-%m-%d %H:%M} UTC, "
                     f"grid origin {np.round(self.workspace.T_base_grid[:3, 3], 4).tolist()} m, "
                     f"{self.workspace.grid_size} x {self.workspace.grid_size} cells of {self.workspace.cell_size * 1e3:.1f} mm")
        return lines

    def not_ready(self) -> list[str]:
        """Why a run must not start (a safety stop, no control script, the pad outside the box)."""
        state = self.arm.state()
        problems = []
        if not state.safety.ok:
            problems.append(f"the controller reports a safety stop: {state.safety}")
        if not self.arm.program_running():
            problems.append("the control script is not running")
        if not self.config.safety.inside_box(state.T_base_tcp[:3, 3]):
            problems.append("the pad is outside the workspace box: jog it inside first")
        return problems

    def first_motion(self, object_height: float) -> list[Waypoint]:
        """The path the session starts with (home), checked here, before the operator is asked."""
        state = self.arm.state()
        path = home_path(self.config.motion, state.T_base_tcp, object_height)
        self.checker.check(path, state.T_base_tcp, state.q)  # limits, tool down, IK every centimetre
        return path


def open_workcell(config: RuntimeConfig, client_log_path: str | None = None) -> Workcell:
    """The backends for ``config`` (backend ur3), the calibration loaded and cross-checked; no connection yet.
    ``client_log_path``: where ur_rtde's own console messages go (beside the recording)."""
    if config.backend != "ur3":
        raise ConfigError(f"{config.source}: backend: {config.backend!r} is not a real workcell (want ur3)")
    calibration = load_workcell_calibration(config)
    tool = tool_for(config)
    checker = PathChecker(config.safety, tool)
    return Workcell(config, calibration, tool, checker, make_arm(config, checker, client_log_path),
                    make_camera(config))


def cycle_parts(problem: Problem, cell: Workcell, recorder: SessionRecorder | None, seed: int = 0) -> CycleParts:
    """The cycle's parts at the workcell (the planner reset on ``problem``)."""
    scene = cell.config.scene_section()
    backends = Backends(arm=cell.arm, camera=cell.camera, workspace=cell.workspace,
                        T_tool0_camera=cell.calibration.T_tool0_camera, checker=cell.checker,
                        object_height=scene.object_height_m, wall_height=scene.wall_height_m)
    return assemble_cycle(problem, backends, cell.config, recorder, seed=seed)
