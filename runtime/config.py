"""The runtime's configuration (YAML): its schema, declared once, and its loader.

Two backends share the planner, perception, motion, safety and cycle sections: ``sim`` (MuJoCo, its
own ``sim`` section; ``configs/sim.yaml`` shows every key with its default and unit) and ``ur3``
(the real workcell: ``robot``, ``camera``, ``calibration_file``, ``mount``, ``workspace`` and
``scene``; ``configs/ur3_sr300.yaml``). A backend's own sections are refused for the other one
(a ``sim`` section in a real-workcell file means a copied sim file, not a setting the arm obeys).
Every key is optional except ``robot.host`` and ``calibration_file`` for ``ur3``; what is left out
takes the default below. Relative paths are relative to the config file's directory and are
stored absolute. The calibration file itself is read by
:func:`npmo.runtime.workcell_config.load_workcell_calibration`, not here: loading a configuration
touches no other file and no network.

The sections are strict frozen models (:mod:`npmo.schema`) with ranges and units on their fields;
the safety cross-checks (speeds within the limits, home inside the workspace box, ...) are in
:mod:`npmo.runtime.config_checks`. Every mistake in a file is reported at once, each a line naming
the file and the key (:class:`ConfigError`)::

    configs/x.yaml: motion.slide_speed: expected a number > 0, got 'fast'

``npmo config schema`` writes the JSON schema (:func:`json_schema`); ``--set key=value`` overrides a
key (:func:`apply_overrides`); :func:`perception_config` builds perception's settings from it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from collections.abc import Sequence
from typing import Annotated, Any, Literal, TypeVar

from pydantic import Field, PrivateAttr, field_validator

from npmo.schema import (Int, Schema, SchemaError, Text, Vec3, Via, file_schema, parse_assignments, read_yaml, set_dotted,
                         validate, vector)

from ..calibration.tool import CAMERA_OFFSET_XYZ_M, ToolSpec
from ..calibration.workspace import DEFAULT_CELL_SIZE_M, DEFAULT_CENTRE_X_M, DEFAULT_GRID_SIZE
from ..configs import config_path
from ..drivers.limits import SafetyLimits
from .perception_overrides import MatchingOverrides, PipelineOverrides, perception_config  # noqa: F401 (re-exported)

# The shipped configs/sim.yaml (package data of npmo.configs: a checkout's file, or an installed wheel's).
DEFAULT_CONFIG_PATH = config_path("sim.yaml")

BACKENDS = ("sim", "ur3")
# The top-level keys only one backend takes; the other keys are shared.
BACKEND_KEYS: dict[str, tuple[str, ...]] = {
    "sim": ("sim",),
    "ur3": ("robot", "camera", "calibration_file", "mount", "workspace", "scene"),
}
# Keys without a default, by backend: what they are (for the error when left out).
_REQUIRED: dict[str, dict[str, str]] = {
    "ur3": {"robot.host": "the UR controller's IPv4 address or hostname",
            "calibration_file": "the hand-eye calibration (npmo calibrate handeye writes it)"},
}
# Keys holding a file or directory path: resolved against the config file's directory.
_PATH_KEYS = ("calibration_file", "camera.recording")


class ConfigError(SchemaError):
    """A bad runtime configuration: one line per mistake, ``{file}: {dotted.key}: {what is wrong}``."""


_Section = TypeVar("_Section", bound=Schema)


def _default_greedy_k() -> int:
    from ..policies.planners import DEFAULT_GREEDY_K  # here, not at the top: it loads the compiled grid kernels

    return DEFAULT_GREEDY_K


class PlannerSettings(Schema):
    name: Text = Field("mcts", description="a planner of npmo.policies.planners.PLANNERS (mcts, greedy, greedy-k, ...)")
    budget_seconds: float | None = Field(1.0, gt=0, description="s per decision; null: the planner's own default, or "
                                         "with budget_nodes no time limit at all")
    # A time limit makes a decision depend on the machine's speed and load: the same scene and seed
    # can plan differently run to run. Simulations alone (budget_seconds null) plan the same.
    budget_nodes: Int | None = Field(None, ge=1, description="MCTS simulations per decision, at most; null: the "
                                     "planner's own; with budget_seconds null, decisions are limited by "
                                     "simulations alone and a session replans the same for the same seed")
    seed: Int = Field(0, ge=0, description="planner seed")
    k: Int = Field(default_factory=_default_greedy_k, ge=1, description="greedy-k's randomized runs per plan "
                   "(default npmo.policies.planners.DEFAULT_GREEDY_K)")


class PerceptionSettings(Schema):
    max_attempts: Int = Field(3, ge=1, description="consecutive perception failures (blocking diagnostics) before FAULT")
    # Perception's confidence is low also for a perfect fit whose next-best pose is close (thin bars): keep it small.
    min_confidence: float = Field(0.05, ge=0, le=1, description="an object estimate below this counts as a failed perception")
    # "At target" is decided on the continuous pose (issue 14): 2 mm and 3 deg are the final-error goals
    # of the closed loop (issue 16: p95 <= 2 mm, <= 3 deg). Below half a cell and half a rotation bin
    # (7.5 deg), so that a pose within them always rounds to the target's grid pose; the cell bound is
    # checked against the grid's cell size (:func:`tolerance_problems`).
    target_tolerance_mm: float = Field(2.0, gt=0, le=25, description="mm an object's centre may lie from its "
                                       "target's and still be at its target; below half a cell")
    target_tolerance_deg: float = Field(3.0, gt=0, lt=7.5, description="degrees an object may be turned from its "
                                        "target (modulo its symmetry) and still be at its target")
    # A fit's sigma is its score's curvature: it leaves out perception's systematic error (pixels eroded at
    # edges, the render's quantisation). `npmo bench perception --suite hard --layouts 50` (643 objects):
    # 19.6 % of position errors lay beyond 2 sigma, 1.9 % with 0.3 mm; of yaw errors 15.0 %, 5.8 % with
    # 0.5 deg (a larger yaw floor would ask corrective pushes for turns under 2 deg). DONE (the target
    # check) takes each estimate's uncertainty as at least these; ground truth has none.
    pose_sigma_floor_mm: float = Field(0.3, ge=0, le=5, description="mm: the least one-sigma position "
                                       "uncertainty a perceived pose has when DONE is decided")
    pose_sigma_floor_deg: float = Field(0.5, ge=0, lt=7.5, description="degrees: the least one-sigma yaw "
                                        "uncertainty a perceived pose has when DONE is decided")
    pipeline: PipelineOverrides = Field(default_factory=PipelineOverrides,
                                        description="overrides of perception.pipeline.PerceptionConfig")
    matching: MatchingOverrides = Field(default_factory=MatchingOverrides,
                                        description="overrides of perception.matching.MatchConfig")


Position = Vec3


class MotionSettings(Schema):
    home_position_m: Position = Field((0.31, 0.0, 0.30), description="m, base frame: the pad for looking (the camera sees the grid)")
    home_yaw_rad: float = Field(0.0, ge=-2 * math.pi, le=2 * math.pi, description="rad (the range catches degrees)")
    travel_height_m: float = Field(0.05, gt=0, description="m the pad stays above object tops while travelling")
    press_depth_m: float = Field(0.003, gt=0, le=0.01, description="m below an object's top the pad is commanded to while "
                                 "sliding: the compliant press's travel (the force is press_force_n)")
    # A few newtons: a 1 g tile on laminate needs 0.3 x (F + 0.01 N) to slide and the rubber pad
    # grips with 1.0 x F, so any force grips; more only presses harder into the part.
    press_force_n: float | None = Field(3.0, gt=0, le=20, description="N the pad presses an object's top with while "
                                        "sliding (force mode; below safety.max_contact_force); null: by position only")
    travel_speed: float = Field(0.15, gt=0, description="m/s, <= safety.max_tcp_speed")
    descend_speed: float = Field(0.03, gt=0, description="m/s, <= safety.max_tcp_speed")
    slide_speed: float = Field(0.05, gt=0, description="m/s, <= safety.max_tcp_speed")
    lift_speed: float = Field(0.05, gt=0, description="m/s, <= safety.max_tcp_speed")
    acceleration: float = Field(0.5, gt=0, description="m/s^2, <= safety.max_tcp_acceleration")
    slide_blend_m: float = Field(0.001, ge=0, description="m blend between slide waypoints, <= safety.max_blend")
    waypoint_spacing_cells: Int = Field(4, ge=1, description="the slide keeps every k-th grid pose of the path "
                                        "(and every corner/rotation change)")
    # Off by default: measured with the check on (npmo bench loop, 5 seeds), the planner, which
    # knows the grid world's rules and not rigid bodies, offers pushes the check refuses until the
    # episode's push limit (README, "Rigid-body sweeps").
    sweep_clearance_m: float | None = Field(None, ge=0, le=0.002, description="m a pushed body's rigid sweep must "
                                            "keep from other bodies and walls; null: no sweep check")
    # The camera is 0.12 m above the pad: 0.27 m above the table here, clear of the SR300's 0.2 m
    # minimum range over 3 cm walls. From there the yaw of tiles of 1 to 4 cells is measured to 0.6 deg
    # (median; p95 2.4) where from home it is 2.7 (p95 6.4): ``tests/bench_close_look.py``.
    close_look_height_m: float = Field(0.15, ge=0.05, le=0.5, description="m, base frame: the pad's height for "
                                       "a close look from straight above objects that a look left unconfirmed "
                                       "at their targets (the camera is higher by the mount)")
    relook_offset_m: float = Field(0.05, ge=0, le=0.1, description="m: a failed look is retried from home moved this far "
                                   "(toward what it missed, else 8 directions in turn)")


_LIMITS = SafetyLimits()


class SafetySettings(Schema):
    """The schema of :class:`npmo.drivers.limits.SafetyLimits` (its defaults): ``safety`` builds one."""

    workspace_min: Position = Field(_LIMITS.workspace_min, description="m, base frame: the box the TCP must stay in")
    workspace_max: Position = Field(_LIMITS.workspace_max, description="m, base frame")
    max_tcp_speed: float = Field(_LIMITS.max_tcp_speed, gt=0, description="m/s")
    max_tcp_acceleration: float = Field(_LIMITS.max_tcp_acceleration, gt=0, description="m/s^2")
    max_blend: float = Field(_LIMITS.max_blend, ge=0, description="m")
    max_contact_force: float = Field(_LIMITS.max_contact_force, gt=0, description="N at the pad")
    max_joint_torque_fraction: float = Field(_LIMITS.max_joint_torque_fraction, gt=0, le=1,
                                             description="of the UR3's rated joint torques")
    max_step_m: float = Field(_LIMITS.max_step_m, gt=0, description="m: a longer waypoint-to-waypoint jump is refused")


class CycleSettings(Schema):
    max_cycles: Int = Field(100, ge=1, description="perceive-plan-execute cycles per session")
    max_consecutive_mismatches: Int = Field(5, ge=1, description="pushes in a row whose own object did not end where "
                                            "planned before FAULT (a push that only moved a neighbour is no failed push)")
    max_recoveries: Int = Field(3, ge=0, description="RECOVER attempts in a session before FAULT")
    max_corrections: Int = Field(2, ge=0, description="corrective pushes per object (on its target cell, off it "
                                 "beyond the tolerance) before the session ends not_reached")
    plan_ahead: bool = Field(True, description="plan the next decision from the predicted layout while a push runs "
                             "(used when the look after it agrees, else planned afresh)")


class FaultSettings(Schema):
    """A fault injected into the simulated workcell (:mod:`npmo.runtime.fault_injection`)."""

    kind: Literal["camera_drop", "camera_freeze", "camera_nan", "camera_wrong_size", "arm_fault", "object_slip",
                  "planner_raise", "planner_overrun"] = Field(description="what goes wrong")
    at: Int = Field(1, ge=1, le=100000, description="the n-th call of its seam it strikes (camera read, push, "
                    "planner decision), 1-based")
    count: Int = Field(1, ge=1, le=100000, description="calls in a row it strikes")


class SimSettings(Schema):
    realtime: bool = Field(False, description="pace the simulation to the wall clock")
    depth_noise: bool = Field(True, description="the depth camera's noise model on rendered frames")
    camera_seed: Int = Field(0, ge=0, description="seed of the depth noise")
    table: Literal["laminate", "slick"] = Field("laminate", description="laminate: a real table (5 mm ABS tiles on a "
                                                "laminate worktop, friction 0.3); slick: 15 mm, 0.1 kg parts at "
                                                "friction 0.02 (ice), the table the loop was built on (not a real one)")
    faults: list[FaultSettings] = Field(default_factory=list, max_length=64, description="faults injected on purpose (camera, arm, "
                                              "planner), for testing that each ends safely; none by default")


def _pad_in_tool0() -> tuple[float, float, float]:
    """The simulated tool's pad face in tool0 (``ToolSpec().T_tool0_pad()``): the real tool's default."""
    x, y, z = ToolSpec().T_tool0_pad()[:3, 3]
    return (float(x), float(y), float(z))


def _default_grid_origin() -> tuple[float, float, float]:
    """The origin of calibration.workspace's default grid (0.288 m square centred 0.37 m ahead)."""
    half = DEFAULT_GRID_SIZE * DEFAULT_CELL_SIZE_M / 2
    return (round(DEFAULT_CENTRE_X_M - half, 9), round(-half, 9), 0.0)


class RobotSettings(Schema):
    """The UR3 over ur-rtde (backend ur3)."""

    host: Text = Field(description="the controller's IPv4 address or hostname (required)")
    rtde_frequency_hz: Literal[125, 500] | None = Field(None, description="Hz: 125 (CB3) or 500 (e-Series); "
                                                       "null: the controller's own rate")
    connect_timeout_s: float = Field(5.0, gt=0, le=60, description="s: building the RTDE and dashboard connections")
    command_timeout_s: float = Field(2.0, gt=0, le=30, description="s: any single call to the controller (the watchdog)")
    move_timeout_margin_s: float = Field(5.0, ge=0, le=60, description="s: a path move may take its duration plus this")
    # At 0.25 m/s the arm moves 25 cm in a second: a state older than that is not live.
    stale_state_s: float = Field(0.1, gt=0, le=1, description="s: a state not advanced for this long is a fault")
    # stopL's deceleration: at least motion.acceleration (a stop never takes longer than the planned
    # ramp-down) and at most safety.max_tcp_acceleration (no commanded motion exceeds the limits).
    stop_deceleration: float = Field(1.0, gt=0, description="m/s^2 for stopL")
    # Per coordinate: a UR3 tool, not a typo in mm.
    tcp_offset_m: vector(3, ge=-0.3, le=0.3) = Field(default_factory=_pad_in_tool0,  # type: ignore[valid-type]
                                                     description="m, the pad tip in tool0: the controller's TCP")

    @field_validator("host")
    @classmethod
    def _a_host(cls, host: str) -> str:
        from .config_checks import check_host

        return check_host(host)


class CameraSettings(Schema):
    """The wrist depth camera (backend ur3)."""

    driver: Literal["realsense", "recorded"] = Field("realsense", description="realsense, or recorded (frames in the "
                                                     "project's depth-frame format)")
    serial: Text | None = Field(None, description="realsense: the camera's serial; null: the only camera attached")
    width: Int = Field(640, ge=16, le=4096, description="px")
    height: Int = Field(480, ge=16, le=4096, description="px")
    fps: Int = Field(30, ge=1, le=300, description="frames per second")
    frame_timeout_s: float = Field(1.0, gt=0, le=30, description="s waiting for one frame")
    recording: Text | None = Field(None, description="recorded: the frames directory (required then, refused otherwise)")


class MountSettings(Schema):
    """The camera mount's drawing values (``T_tool0_camera``, optical frame): the calibration must agree."""

    # The calibration file's MAX_MOUNT_OFFSET_M bounds each coordinate.
    nominal_xyz_m: vector(3, ge=-0.25, le=0.25) = Field(CAMERA_OFFSET_XYZ_M, description="m")  # type: ignore[valid-type]
    nominal_rpy_deg: vector(3, ge=-180, le=180) = Field(  # type: ignore[valid-type]
        (0.0, 0.0, 0.0), description="degrees: fixed-axis roll, pitch, yaw (calibration.transforms)")
    tolerance_m: float = Field(0.02, gt=0, le=0.1, description="m")
    tolerance_deg: float = Field(5.0, gt=0, le=45, description="degrees")


class WorkspaceSettings(Schema):
    """Where the grid should lie and what grid it is: the calibration's T_base_grid must agree."""

    nominal_grid_origin_m: vector(3, ge=-1, le=1) = Field(default_factory=_default_grid_origin,  # type: ignore[valid-type]
                                                          description="m, base frame: the outer corner of cell (0, 0)")
    tolerance_m: float = Field(0.02, gt=0, le=0.1, description="m")
    cell_size_m: float = Field(DEFAULT_CELL_SIZE_M, gt=0, le=0.05, description="m: the scenarios' cell size")
    grid_size: Int = Field(DEFAULT_GRID_SIZE, ge=2, le=1024, description="cells per side")


class SceneSettings(Schema):
    """The real objects and walls (the simulation's are sim_backend.scene.SceneConfig's)."""

    object_height_m: float = Field(0.015, gt=0, le=0.1, description="m (tiles: below width / (2 x friction))")
    wall_height_m: float = Field(0.05, gt=0, le=0.2, description="m")


class RuntimeConfig(Schema):
    """A whole runtime configuration; ``source`` is the file it came from (not a key, not compared)."""

    backend: Literal["sim", "ur3"] = Field("sim", description="sim (MuJoCo) or ur3 (the real workcell)")
    planner: PlannerSettings = Field(default_factory=PlannerSettings)
    perception: PerceptionSettings = PerceptionSettings()
    motion: MotionSettings = MotionSettings()
    safety: Annotated[SafetyLimits, Via(SafetySettings, lambda s: SafetyLimits(**dict(s)))] = Field(
        SafetyLimits(), description="npmo.drivers.limits.SafetyLimits: every path is checked against these")
    cycle: CycleSettings = CycleSettings()
    # Backend sim only (null for ur3).
    sim: SimSettings | None = SimSettings()
    # Backend ur3 only (null for sim); parse_config fills them for ur3.
    robot: RobotSettings | None = None
    camera: CameraSettings | None = None
    calibration_file: Text | None = Field(None, description="the hand-eye calibration file (absolute once loaded)")
    mount: MountSettings | None = None
    workspace: WorkspaceSettings | None = None
    scene: SceneSettings | None = None
    _source: str = PrivateAttr("<defaults>")

    @property
    def source(self) -> str:
        return self._source

    def __eq__(self, other: object) -> bool:  # two files that say the same are equal
        return isinstance(other, RuntimeConfig) and type(other) is type(self) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        """Every setting of the backend as plain YAML-able values (lists for tuples), without the
        other backend's sections: ``parse_config(config.to_dict()) == config``."""
        return {k: v for k, v in super().to_dict().items() if v is not None}

    def replace(self, **changes: Any) -> "RuntimeConfig":
        return _with_source(super().replace(**changes), self.source)

    # A backend's own sections, for code that runs only with that backend: parse_config fills them
    # (ur3: robot, camera, mount, workspace, scene; sim: sim), so one missing means a config of the
    # other backend reached that code: a one-line ConfigError, not an AttributeError on None.
    def robot_section(self) -> RobotSettings:
        return self._section("robot", self.robot)

    def camera_section(self) -> CameraSettings:
        return self._section("camera", self.camera)

    def mount_section(self) -> MountSettings:
        return self._section("mount", self.mount)

    def workspace_section(self) -> WorkspaceSettings:
        return self._section("workspace", self.workspace)

    def scene_section(self) -> SceneSettings:
        return self._section("scene", self.scene)

    def sim_section(self) -> SimSettings:
        return self._section("sim", self.sim)

    def _section(self, name: str, value: _Section | None) -> _Section:
        if value is None:
            raise ConfigError(f"{self.source}: {name}: backend {self.backend} has no {name} section")
        return value


def _with_source(config: RuntimeConfig, source: str) -> RuntimeConfig:
    config._source = source  # a private attribute: not a field, allowed on a frozen model
    return config


def load_config(path: str | os.PathLike[str]) -> RuntimeConfig:
    """Read and validate a runtime configuration file; an empty file gives the defaults."""
    try:
        data = read_yaml(path)
    except SchemaError as exc:
        raise ConfigError(exc.lines) from None
    return parse_config({} if data is None else data, str(path))


def parse_config(data: Any, source: str = "<dict>", base_dir: str | os.PathLike[str] | None = None) -> RuntimeConfig:
    """Validate already-parsed YAML (a mapping, as :meth:`RuntimeConfig.to_dict` gives) into a config.

    Relative paths resolve against ``base_dir``, by default the directory of ``source`` (the
    current directory for a ``source`` that names no file's place, like ``<dict>``)."""
    from .config_checks import backend_problems, cross_check

    problems = backend_problems(data, source)
    if problems:
        raise ConfigError(problems)
    filled = _with_backend_sections(data)
    try:
        config = validate(RuntimeConfig, filled, source)
    except SchemaError as exc:
        raise ConfigError(exc.lines) from None
    config = _resolve_paths(config, Path(source).parent if base_dir is None else Path(base_dir))
    problems = cross_check(config, source) + tolerance_problems(config, _config_cell_size(config), source)
    if problems:
        raise ConfigError(problems)
    return _with_source(config, source)


def tolerance_problems(config: RuntimeConfig, cell_size_m: float, source: str, where: str = "") -> list[str]:
    """The target tolerance's position not below half a cell of ``cell_size_m`` (a pose within it
    would round onto a neighbouring cell): one line naming the key, ``where`` saying whose cell."""
    tolerance_mm, half_mm = config.perception.target_tolerance_mm, cell_size_m * 1e3 / 2
    if tolerance_mm < half_mm:
        return []
    return [f"{source}: perception.target_tolerance_mm: {tolerance_mm:g} mm is not below half a cell "
            f"({half_mm:g} mm of {cell_size_m * 1e3:g} mm cells{where})"]


def _config_cell_size(config: RuntimeConfig) -> float:
    """The cell size a configuration's grid has: the workcell's ``workspace.cell_size_m``; for the
    simulation the scenarios' default (a scenario's own is checked when it is loaded)."""
    return config.workspace.cell_size_m if config.workspace is not None else DEFAULT_CELL_SIZE_M


def _with_backend_sections(data: Any) -> Any:
    """``data`` with a section written empty (``motion:``) as one without keys, and for ur3 its own
    sections present (a left-out ``camera`` takes the defaults), no ``sim``, and the press by
    position unless the file says otherwise (the ur-rtde backend does not drive force mode yet)."""
    if not isinstance(data, dict):
        return data
    filled = {k: {} if v is None and k != "calibration_file" else v for k, v in data.items()}
    if data.get("backend") == "ur3":
        for key in BACKEND_KEYS["ur3"]:
            if key != "calibration_file":
                filled.setdefault(key, {})
        filled["sim"] = None
        motion = filled.get("motion")
        if motion is None or isinstance(motion, dict):
            filled["motion"] = {**UR3_PRESS_BY_POSITION, **(motion or {})}
    return filled


# The workcell's press until the ur-rtde backend drives the UR's force mode: 1 mm into the top by
# position (about 13 N on a stiff arm), no press force.
UR3_PRESS_BY_POSITION: dict[str, Any] = {"press_force_n": None, "press_depth_m": 0.001}


def _resolve_paths(config: RuntimeConfig, base_dir: Path) -> RuntimeConfig:
    """Each path key made absolute: ``~`` expanded, a relative path joined to ``base_dir``."""

    def absolute(path: str | None) -> str | None:
        return None if path is None else os.path.abspath(base_dir / os.path.expanduser(path))

    changes: dict[str, Any] = {}
    for key in _PATH_KEYS:
        section, _, name = key.rpartition(".")
        if not section:
            changes[name] = absolute(getattr(config, name))
        elif getattr(config, section) is not None:
            holder = getattr(config, section)
            changes[section] = holder.replace(**{name: absolute(getattr(holder, name))})
    return config.replace(**changes)


def apply_overrides(config: RuntimeConfig, settings: Sequence[str], source: str = "--set") -> RuntimeConfig:
    """``config`` with each ``dotted.key=value`` of ``settings`` (``--set``; the value a YAML scalar or
    list) set; :class:`ConfigError` naming ``source`` and the key for a bad key or value."""
    try:
        values = parse_assignments(settings, source)
    except SchemaError as exc:
        raise ConfigError(exc.lines) from None
    return with_settings(config, values, source)


def with_settings(config: RuntimeConfig, values: dict[str, Any], source: str | None = None) -> RuntimeConfig:
    """``config`` with each ``dotted.key: value`` of ``values`` set, validated and cross-checked as a
    file's would be (errors name ``source``, by default the config's file); relative paths among
    the values are relative to the current directory."""
    source = config.source if source is None else source
    try:
        data = set_dotted(config.to_dict(), values, source)
    except SchemaError as exc:
        raise ConfigError(exc.lines) from None
    return _with_source(parse_config(data, source, base_dir=Path.cwd()), config.source)


def json_schema() -> dict[str, Any]:
    """The JSON schema of a runtime config file, for editors (``npmo config schema``)."""
    return file_schema(RuntimeConfig, "npmo runtime config")
