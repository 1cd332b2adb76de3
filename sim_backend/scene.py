"""The simulated workcell as a MuJoCo model: table, UR3, press-slip tool, wrist camera, objects, walls.

``build_scene(layout, workspace, tool, config)`` turns a :class:`~npmo.policies.problem.Problem`
(and the poses to place its objects at, by default its initial poses) into an ``MjModel`` and a
:class:`SceneIndex` of the ids that backends need. Frames: the world frame is the robot base frame
(REP 103; z = 0 on the table top): the URDF's ``base`` frame, i.e. ``base_link`` turned pi about z.

What is in the model (numbers from the prototype in ``sim-notes.md``; all in :class:`SceneConfig`):

- the UR3 from :mod:`npmo.sim_backend.ur3_mjcf`, ``gravcomp`` on its bodies, armature on its
  joints, one position actuator per joint (kp per joint, ``dampratio`` 1, the UR3 torque limits as
  ``forcerange``), base_link/shoulder_link collisions excluded (the welded base's hull overlaps);
- the press-slip tool on ``tool0``: a rod geom and a rounded tip (the pad, a capsule) (pad friction, condim 4, priority 1,
  the press solref/solimp) and a site ``pad`` on the pad face, frame = ``ToolSpec.T_tool0_pad``;
- a camera ``wrist_camera`` on ``tool0``. ``SceneConfig.T_tool0_camera`` is the *optical* frame
  (x right, y down, z along the view, the pinhole convention of the depth frames); MuJoCo's camera
  looks along its -z with y up, i.e. the optical frame turned pi about x. Intrinsics in SceneIndex;
- each object ``obj_<i>`` as a free body of boxes covering its cells (cells merged into
  rectangles: one box for a full rectangle), its origin at the body centre of
  ``object_pose_in_base(workspace, shape, pose, height / 2)``, in the problem's colour for it
  (``Problem.colors[i]``: the scenario's ``color:``, else the default palette);
- walls as fixed boxes ``wall_<k>`` on the table (wall cells merged into rectangles);
- colours: objects, walls (``SceneConfig.wall_rgb``) and table (``table_rgb``) share one matte
  material; a room's light: ambient (the headlight) and a directional light from above, which
  render a horizontal top at 0.93 of its sRGB colour, the sides darker;
- optionally (``SceneConfig.board``, off by default) a ChArUco calibration board lying on the
  table at ``SceneConfig.T_base_board``: a slab of the board's thickness and, on its face, a plane
  textured with the board's image (``calib_board``: not colliding, matte, the texture's pixel edges
  on the squares' edges), cached as a PNG beside the converted arm;
- options: timestep, implicitfast, elliptic cone, noslip iterations, impratio; an offscreen
  buffer of the camera's size; ``znear``; a keyframe ``home`` (arm at ``config.home_q``, objects
  where they were placed, ctrl = home).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from npmo.calibration.board import BoardSpec
from npmo.calibration.tool import ToolSpec, nominal_camera_mount
from npmo.calibration.workspace import Workspace, object_pose_in_base
from npmo.drivers.types import CameraIntrinsics
from npmo.policies.colors import DEFAULT_PALETTE, TABLE_RGB, WALL_RGB, Rgb
from npmo.policies.problem import Problem
from npmo.quoting import shown

from .ur3_mjcf import UR3_ARM_BODIES, UR3_JOINTS, UR3_TORQUE_LIMITS, cache_dir, ur3_mjcf

Vec3 = tuple[float, float, float]


def _default_home_q() -> tuple[float, ...]:
    # Tool vertical (z down, yaw 0), pad at (0.31, 0, 0.30) m in the base frame: the default camera
    # (6 cm along tool0 x) sits 0.42 m above the default grid's centre (0.37, 0, 0) and sees all of
    # it. Solved once with calibration.robot_model.ToolDownIK (errors below 1e-6 m).
    return (2.77073, -1.492024, 0.965822, -1.044594, -1.570796, -1.941659)


@dataclass(frozen=True)
class SceneConfig:
    """Everything of the simulated workcell that is not the layout, the workspace or the tool."""

    # NOT A REAL TABLE (issue 16): the defaults are the slick table the loop was built on. Objects
    # 1.5 cm tall, 0.1 kg each whatever their size (real parts this size weigh grams), friction
    # 0.02 (ice is about 0.03): a 4.5 mm bar pressed on top and slid tips over unless friction *
    # height < half its width minus the press point's offset from its axis. ``laminate_tiles()`` is
    # a real table (laminate, 5 mm ABS tiles at their density, friction 0.3, rigid contacts, a flat
    # pad, a 0.25 ms step): the runtime config's ``sim.table: laminate``.
    object_height: float = 0.015
    object_mass: float | None = 0.1  # kg per object (spread over its boxes by volume); None: object_density
    object_density: float = 1050.0  # kg/m^3 where object_mass is None (ABS: 1.03-1.07 g/cm^3, suppliers' datasheets)
    object_friction: Vec3 = (0.02, 0.002, 0.0001)  # sliding, torsional, rolling
    # Object colours are the problem's (``Problem.colors``: a scenario's ``color:``, else the default
    # palette); the table and the walls take these (npmo.policies.colors says where they come from).
    table_rgb: Rgb = TABLE_RGB
    wall_rgb: Rgb = WALL_RGB
    # Two-colour parts: the object's colour only in a cap of this thickness on top, the rest (the
    # core, and so the underside) in ``object_core_rgb``, as two-colour ABS sheet is made (a coloured
    # cap layer co-extruded on a white core, the stock engraved signs are cut from). A part turned
    # over, or lying on its side, shows its core on top, which perception reports; a one-colour part
    # turned over looks exactly as it did. None: one colour throughout.
    object_core_rgb: Rgb | None = None
    object_cap_m: float = 0.0
    # Each outer face of an object sits this far inside its cells: objects on touching cells have a
    # gap of twice this, as real parts do (exactly touching boxes drag each other along).
    object_clearance_m: float = 0.0003
    # table (top at z = 0) and walls
    table_friction: Vec3 = (0.02, 0.002, 0.0001)
    table_size: tuple[float, float] = (1.2, 1.2)  # m, x and y
    table_centre_xy: tuple[float, float] = (0.25, 0.0)
    table_thickness: float = 0.04
    wall_height: float = 0.05
    wall_friction: Vec3 = (0.02, 0.002, 0.0001)
    # the table's and the walls' contact softness (MuJoCo's defaults; two geoms' are averaged)
    surface_solref: tuple[float, float] = (0.02, 1.0)
    surface_solimp: tuple[float, float, float, float, float] = (0.9, 0.95, 0.001, 0.5, 2.0)
    # contacts of the pressed pad and the objects (and the pad's priority over them)
    condim: int = 4
    press_solref: tuple[float, float] = (0.01, 1.0)
    press_solimp: tuple[float, float, float, float, float] = (0.95, 0.99, 0.001, 0.5, 2.0)
    pad_priority: int = 1
    pad_face_half_m: float | None = None  # None: a rounded tip; else a flat square face this half-wide
    tool_mass: float = 0.05  # kg, rod and pad together
    # The pad rides on a compliant plunger along the tool's axis, pushed out by a force actuator:
    # the sim's counterpart of the UR's force mode (compliant z with a target force), and of an
    # active constant-force flange. It presses with the force a waypoint asks for
    # (``Waypoint.press_force``) whatever the arm's position error within the stroke, and with
    # ``plunger_hold_force`` otherwise (kept extended against its stop). The stroke is a force-
    # mode press's travel; past it the press turns rigid and the contact limit stops the arm.
    plunger_stroke_m: float = 0.006
    plunger_hold_force: float = 0.2  # N
    plunger_damping: float = 2.0  # N s/m: settles a press in a few ms without bouncing
    plunger_mass: float = 0.005  # kg, the pad and its slider
    # its end stop: hard (a mass-scaled soft stop lets a 5 g slider pushed with 3 N overshoot by mm)
    plunger_limit_solref: tuple[float, float] = (0.004, 1.0)
    plunger_limit_solimp: tuple[float, float, float, float, float] = (0.99, 0.9999, 0.0002, 0.5, 2.0)
    # wrist camera: T_tool0_camera is the optical frame (x right, y down, z forward), by default the
    # mount by drawing (calibration.tool.CAMERA_OFFSET_XYZ_M)
    T_tool0_camera: np.ndarray = field(default_factory=nominal_camera_mount)
    camera_width: int = 640
    camera_height: int = 480
    camera_fovy_deg: float = 54.0
    znear: float = 0.01  # MuJoCo's map/znear: a fraction of the model's extent
    # arm
    kp: tuple[float, ...] = (3000.0, 3000.0, 2000.0, 1000.0, 1000.0, 1000.0)  # Nm/rad
    dampratio: float = 1.0
    torque_limits: tuple[float, ...] = UR3_TORQUE_LIMITS  # Nm, actuator forcerange
    armature: float = 0.1
    gravcomp: bool = True
    home_q: tuple[float, ...] = field(default_factory=_default_home_q)
    # physics options
    timestep: float = 0.002
    integrator: str = "implicitfast"
    cone: str = "elliptic"
    noslip_iterations: int = 5
    impratio: float = 1.0
    # MuJoCo's island sleeping: objects at rest stop being simulated until something awake touches
    # them. Off by default (the prototype's recipe); with 20 resting objects it is ~25x faster.
    sleep: bool = True
    # An optional ChArUco board on the table (hand-eye calibration): its pattern and its pose
    # T_base_board (the board frame: origin at its image's top-left corner, z into the board, so
    # face up means z down; the origin on the board's face). None: no board (the default).
    board: BoardSpec | None = None
    T_base_board: np.ndarray | None = None
    board_texture_px_per_square: int = 128

    @classmethod
    def laminate_tiles(cls, **changes) -> "SceneConfig":
        """A real table: a high-pressure laminate (melamine) worktop, ABS walls, tiles cut from 5 mm
        ABS sheet (a stock thickness) at ABS's density (0.1 g per cell: 4.5 x 4.5 x 5 mm). ABS on ABS
        and on laminate slides at about 0.3 (plastics on wood, laminate or plastic: 0.25-0.5; MuJoCo
        takes the larger of two geoms' coefficients, so all carry the same). Pressed on its axis and
        slid, a one-cell (4.5 mm) bar stays up below 7.5 mm at 0.3; below 5 mm with the press 0.75 mm
        off its axis (sim-notes, "Press-slip").

        Three things MuJoCo needs for gram parts pressed with newtons (``tests/bench_press_trials.py
        --table laminate`` measures them; with any one missing, slid bars tip or fly off):

        - contacts of rigid bodies: MuJoCo's contact is a spring whose stiffness scales with the
          body's mass, so a 0.1 g tile pressed with 3 N sinks ~2 mm into the table with its default
          softness. A time constant of 4 ms (twice the step it must exceed) and an impedance of 0.9999
          leave ~0.1 mm (ABS on laminate: microns; the sim's floor);
        - a flat pad face (a 3 mm square rubber tip: ``pad_face_half_m``), as a press-slip tool's
          pad is: a rounded tip's single contact lets a pressed tile roll under it;
        - a 0.25 ms step: a 1 g tile's rotational inertia is so small that one 2 ms step of
          unbalanced contact forces, when its trailing corners lift, spins it 20 deg; at 0.5 ms a
          pressed 6 x 4 tile creeps 4 mm behind the pad over a 22 cm slide (the press trials'
          ``long`` move), a numerical slip (rubber on ABS under 3 N does not creep) that over a
          planner's 60 cm paths walked the pad off a 9 mm bar's edge and tipped it; at 0.25 ms it
          is under 0.25 mm for every shape;
        - friction as stiff as the contact (``impratio`` 10): at 1 a pressed tile creeps ~1 mm
          behind the pad over a 10 cm slide.
        """
        rigid_solimp = (0.99, 0.9999, 0.0005, 0.5, 2.0)
        real = dict(object_height=0.005, object_mass=None, object_density=1050.0,
                    object_friction=(0.3, 0.005, 0.0001), table_friction=(0.3, 0.005, 0.0001),
                    wall_friction=(0.3, 0.005, 0.0001),
                    press_solref=(0.004, 1.0), press_solimp=rigid_solimp,
                    surface_solref=(0.004, 1.0), surface_solimp=rigid_solimp,
                    pad_face_half_m=0.0015, timestep=0.00025,
                    # friction as stiff as the contact (MuJoCo's elliptic cones let a pressed tile
                    # creep ~1 mm behind the pad over a 10 cm slide at 1; 10 is its manipulation value)
                    impratio=10.0,
                    # fixtures as tall as the parts need: pressing a 5 mm top, the tool's 45 mm tip
                    # puts its 16 mm rod 47 mm up, which a 5 cm wall beside the part would stop
                    wall_height=0.03,
                    # two-colour tiles: a 2 mm coloured cap on a white core (a turned-over tile shows
                    # white). 2 mm, not the 0.1-0.3 mm of engraving stock: perception's colour votes
                    # take the pixels within 2 mm of a top's height, the upper side faces among them
                    object_core_rgb=(236, 236, 232), object_cap_m=0.002)
        return cls(**{**real, **changes})

    def rod_clearance_problem(self, tool: ToolSpec, press_depth_m: float, margin_m: float = 0.005) -> str:
        """Why the tool's rod would hit the walls while its pad presses a top (empty if it would not):
        the tip must reach from above the walls to ``press_depth_m`` below an object's top."""
        rod_bottom = self.object_height - press_depth_m + tool.pad_thickness
        if rod_bottom >= self.wall_height + margin_m:
            return ""
        return (f"the tool's {tool.pad_thickness * 1e3:g} mm tip, pressing a {self.object_height * 1e3:g} mm top, "
                f"puts its rod {rod_bottom * 1e3:.0f} mm up: not {margin_m * 1e3:g} mm above the "
                f"{self.wall_height * 1e3:g} mm walls")

    def __post_init__(self) -> None:
        t = np.asarray(self.T_tool0_camera, dtype=float)
        if t.shape != (4, 4) or not np.allclose(t[:3, :3] @ t[:3, :3].T, np.eye(3), atol=1e-6):
            raise ValueError("T_tool0_camera must be a 4 x 4 rigid transform")
        object.__setattr__(self, "T_tool0_camera", t)
        for name in ("kp", "torque_limits", "home_q"):
            if len(getattr(self, name)) != len(UR3_JOINTS):
                raise ValueError(f"{name} needs one value per arm joint ({len(UR3_JOINTS)})")
        if not (self.object_height > 0 and self.object_density > 0 and self.wall_height > 0) or \
                (self.object_mass is not None and not self.object_mass > 0):
            raise ValueError("object height, mass or density and wall height must be positive")
        if self.object_core_rgb is not None and not 0 < self.object_cap_m < self.object_height:
            raise ValueError(f"object_cap_m {self.object_cap_m} m: a two-colour part's cap must be thinner than "
                             f"the part ({self.object_height} m) and more than 0")
        for name in ("table_rgb", "wall_rgb") + (("object_core_rgb",) if self.object_core_rgb is not None else ()):
            rgb = getattr(self, name)
            if len(rgb) != 3 or not all(isinstance(v, int) and 0 <= v <= 255 for v in rgb):
                raise ValueError(f"{name} must be three integers 0..255 (sRGB), got {shown(rgb)}")
        if self.camera_width < 1 or self.camera_height < 1 or not 0 < self.camera_fovy_deg < 180:
            raise ValueError("camera size must be positive and fovy within (0, 180) degrees")
        if (self.board is None) != (self.T_base_board is None):
            raise ValueError("a board needs its pose T_base_board, and a pose its board")
        if self.board is not None:
            tb = np.asarray(self.T_base_board, dtype=float)
            r = tb[:3, :3] if tb.shape == (4, 4) else None
            if r is None or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
                raise ValueError("T_base_board must be a 4 x 4 rigid transform")
            if r[2, 2] > -0.99:
                raise ValueError("the board must lie face up (its z axis pointing down, within 8 degrees)")
            object.__setattr__(self, "T_base_board", tb)


@dataclass(frozen=True)
class SceneLayout:
    """A problem and the grid poses its objects are placed at (``None``: its initial poses)."""

    problem: Problem
    poses: tuple[tuple[int, int, int], ...] | None = None

    def placed_poses(self) -> tuple[tuple[int, int, int], ...]:
        poses = self.problem.initial if self.poses is None else tuple((int(x), int(y), int(r)) for x, y, r in self.poses)
        if len(poses) != self.problem.num_objects:
            raise ValueError(f"{len(poses)} poses for {self.problem.num_objects} objects")
        return poses


@dataclass(frozen=True)
class SceneIndex:
    """Names and ids of what backends touch in a built scene."""

    arm_joint_names: tuple[str, ...]
    actuator_ids: np.ndarray  # (6,) actuator ids, base to flange
    arm_qpos_adr: np.ndarray  # (6,)
    arm_dof_adr: np.ndarray  # (6,)
    object_names: tuple[str, ...]  # obj_<i>
    object_body_ids: np.ndarray  # (n,)
    object_qpos_adr: np.ndarray  # (n,) start of each free joint's 7 qpos (x y z qw qx qy qz)
    object_dof_adr: np.ndarray  # (n,) start of each free joint's 6 dofs
    object_geom_ids: tuple[np.ndarray, ...]  # the rendered boxes of each object (filling its cells)
    object_collision_geom_ids: tuple[np.ndarray, ...]  # its colliding boxes (outer faces pulled in)
    wall_geom_ids: np.ndarray
    table_geom_id: int
    pad_geom_id: int
    rod_geom_id: int
    pad_site_id: int
    plunger_actuator_id: int  # the press force (N) along the pad's plunger
    plunger_qpos_adr: int  # the plunger's position (m, 0 = extended, negative = pressed in)
    camera_id: int
    camera_name: str
    tool0_body_id: int
    home_key_id: int
    home_q: np.ndarray  # (6,)
    intrinsics: CameraIntrinsics
    T_tool0_camera: np.ndarray  # optical frame on tool0
    board_geom_id: int = -1  # the textured face of the calibration board (-1: no board)

    @property
    def fx(self) -> float:
        return self.intrinsics.fx

    @property
    def fy(self) -> float:
        return self.intrinsics.fy

    @property
    def cx(self) -> float:
        return self.intrinsics.cx

    @property
    def cy(self) -> float:
        return self.intrinsics.cy

    def arm_q(self, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.arm_qpos_adr].copy()

    def object_pose(self, data: mujoco.MjData, i: int) -> np.ndarray:
        """``T_base_obj`` of object i (its body frame; needs a forward pass since the last step)."""
        b = self.object_body_ids[i]
        t = np.eye(4)
        t[:3, :3] = data.xmat[b].reshape(3, 3)
        t[:3, 3] = data.xpos[b]
        return t

    def T_base_tool0(self, data: mujoco.MjData) -> np.ndarray:
        t = np.eye(4)
        t[:3, :3] = data.xmat[self.tool0_body_id].reshape(3, 3)
        t[:3, 3] = data.xpos[self.tool0_body_id]
        return t

    def T_base_camera(self, data: mujoco.MjData) -> np.ndarray:
        """The camera's optical frame (x right, y down, z forward) in the base frame."""
        return self.T_base_tool0(data) @ self.T_tool0_camera

    def reset_home(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Arm at home holding it, objects where the scene placed them, at rest."""
        mujoco.mj_resetDataKeyframe(model, data, self.home_key_id)
        mujoco.mj_forward(model, data)


# -- geometry helpers ---------------------------------------------------------------------------
def merge_cells(cells) -> list[tuple[int, int, int, int]]:
    """Cover a set of cells with disjoint rectangles: ``(a0, b0, a1, b1)`` inclusive.

    Each row's runs of consecutive cells, then runs spanning the same columns on consecutive rows
    merged into one rectangle; a full rectangle gives one box.
    """
    cell_set = {(int(a), int(b)) for a, b in cells}
    runs: dict[int, list[tuple[int, int]]] = {}
    for a in sorted({a for a, _ in cell_set}):
        bs = sorted(b for aa, b in cell_set if aa == a)
        start = prev = bs[0]
        for b in bs[1:]:
            if b != prev + 1:
                runs.setdefault(a, []).append((start, prev))
                start = b
            prev = b
        runs.setdefault(a, []).append((start, prev))
    rects: list[tuple[int, int, int, int]] = []
    open_rects: dict[tuple[int, int], list[int]] = {}  # (b0, b1) -> [a0, a1]
    for a in sorted(runs):
        current = set(runs[a])
        for key in list(open_rects):
            if key not in current or open_rects[key][1] != a - 1:
                a0, a1 = open_rects.pop(key)
                rects.append((a0, key[0], a1, key[1]))
        for key in runs[a]:
            if key in open_rects:
                open_rects[key][1] = a
            else:
                open_rects[key] = [a, a]
    for key, (a0, a1) in open_rects.items():
        rects.append((a0, key[0], a1, key[1]))
    return sorted(rects)


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return q


def _fmt(values) -> str:
    return " ".join(f"{float(v):.12g}" for v in np.ravel(values))


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k: (v if isinstance(v, str) else _fmt(v)) for k, v in attrs.items()})


# -- the model ----------------------------------------------------------------------------------
def _as_layout(layout) -> SceneLayout:
    if isinstance(layout, SceneLayout):
        return layout
    if isinstance(layout, Problem):
        return SceneLayout(layout)
    raise TypeError(f"expected a Problem or a SceneLayout, got {type(layout).__name__}")


def scene_xml(
    layout: Problem | SceneLayout,
    workspace: Workspace | None = None,
    tool: ToolSpec | None = None,
    config: SceneConfig | None = None,
) -> str:
    """The scene's MJCF (meshes by absolute ``meshdir``); :func:`build_scene` compiles it."""
    layout = _as_layout(layout)
    problem = layout.problem
    workspace = workspace or Workspace(cell_size=problem.cell_size, grid_size=problem.grid_size)
    tool = tool or ToolSpec()
    cfg = config or SceneConfig()
    if not math.isclose(workspace.cell_size, problem.cell_size, rel_tol=1e-9) or workspace.grid_size != problem.grid_size:
        raise ValueError(
            f"the workspace's grid ({workspace.grid_size} cells of {workspace.cell_size} m) is not the problem's"
            f" ({problem.grid_size} cells of {problem.cell_size} m)"
        )
    poses = layout.placed_poses()

    root = ET.fromstring(ur3_mjcf())
    root.set("model", "npmo_workcell")
    worldbody = root.find("worldbody")
    assert worldbody is not None, "the converted arm has a worldbody"
    bodies = {b.get("name", ""): b for b in root.iter("body")}
    joints = {j.get("name", ""): j for j in root.iter("joint")}
    # The world frame is the robot's ``base`` frame (the one the UR controller reports poses in),
    # which is the URDF's base_link turned half a turn about z.
    bodies["base_link"].set("quat", "0 0 0 1")

    _add_options(root, cfg)
    _tune_arm(root, bodies, joints, cfg)
    _add_table(worldbody, cfg)
    if cfg.board is not None:
        assert cfg.T_base_board is not None, "SceneConfig checks a board comes with its pose"
        _add_board(root, worldbody, cfg.board, cfg.T_base_board, cfg)
    _add_tool(bodies["tool0"], tool, cfg)
    key_qpos = [np.asarray(cfg.home_q, dtype=float), np.zeros(1)]  # the arm, then the plunger (extended)
    for i, (shape, pose, rgb) in enumerate(zip(problem.shapes, poses, problem.colors)):
        key_qpos += _add_object(worldbody, i, shape, pose, rgb, workspace, cfg)
    _add_walls(worldbody, problem.walls, workspace, cfg)
    _add_actuators(root, joints, cfg)

    keyframe = ET.SubElement(root, "keyframe")
    _sub(keyframe, "key", name="home", qpos=np.concatenate(key_qpos),
         ctrl=np.concatenate([np.asarray(cfg.home_q, dtype=float), [cfg.plunger_hold_force]]))
    return ET.tostring(root, encoding="unicode")


def _add_options(root: ET.Element, cfg: SceneConfig) -> None:
    """Physics options (timestep, integrator, cone, noslip, sleeping) and the offscreen buffer."""
    option = _sub(
        root, "option", timestep=cfg.timestep, integrator=cfg.integrator, cone=cfg.cone,
        noslip_iterations=str(int(cfg.noslip_iterations)), impratio=cfg.impratio,
    )
    if cfg.sleep:
        _sub(option, "flag", sleep="enable")
    visual = ET.SubElement(root, "visual")
    _sub(visual, "global", offwidth=str(cfg.camera_width), offheight=str(cfg.camera_height))
    _sub(visual, "map", znear=cfg.znear)
    # The headlight as the room's diffuse light (scattered off walls and ceiling, from everywhere):
    # ambient only. The camera lights nothing it sees in colour (a RealSense's projector is infrared),
    # so no diffuse or specular part that would brighten whatever faces the lens.
    _sub(visual, "headlight", ambient=(0.4, 0.4, 0.4), diffuse=(0.0, 0.0, 0.0), specular=(0.0, 0.0, 0.0))
    _add_matte_material(root)


MATTE = "npmo_matte"  # the material of the objects, the walls and the table


def _add_matte_material(root: ET.Element) -> None:
    """One matte material (colours from each geom's rgba). Plastic tiles, extrusions and laminate
    are matte: little specular (0.1 of the light's, a broad lobe, shininess 0.1) and no mirror
    reflection. A glossy finish would put white highlights on the tops under a light above the
    camera and wash out the colours perception reads (MuJoCo's default material: specular 0.5)."""
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    _sub(asset, "material", name=MATTE, specular=(0.1,), shininess=(0.1,), reflectance=(0.0,))


def _rgba(rgb: Rgb) -> tuple[float, float, float, float]:
    """An sRGB colour (0..255) as MuJoCo's rgba. MuJoCo's renderer writes lit colours to the image
    as they are (no sRGB conversion), so a surface lit at 1.0 renders as exactly this colour."""
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0, 1.0)


def _unit(v: Vec3) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


def _tune_arm(root: ET.Element, bodies: dict[str, ET.Element], joints: dict[str, ET.Element], cfg: SceneConfig) -> None:
    """The arm: gravity compensation, armature, the base/shoulder hull overlap excluded."""
    for name in UR3_ARM_BODIES:
        if cfg.gravcomp:
            bodies[name].set("gravcomp", "1")
    for name in UR3_JOINTS:
        joints[name].set("armature", _fmt([cfg.armature]))
    contact = ET.SubElement(root, "contact")
    _sub(contact, "exclude", body1="base_link", body2="shoulder_link")


def _add_table(worldbody: ET.Element, cfg: SceneConfig) -> None:
    """The table (top at z = 0) and the light above it."""
    tx, ty = cfg.table_size
    # The top is a plane: MuJoCo's box-box collision between a 1.2 m table and a 5 mm tile can pick
    # a wrong face for a step, and the tile jumps 4 mm into the table (a pressed tile then tips). A
    # plane's contacts with a box are exact. The slab under it is drawn only.
    _sub(
        worldbody, "geom", name="table", type="plane", size=(tx / 2, ty / 2, 0.01),
        pos=(cfg.table_centre_xy[0], cfg.table_centre_xy[1], 0.0),
        friction=cfg.table_friction, condim=str(cfg.condim), rgba=_rgba(cfg.table_rgb), material=MATTE,
        solref=cfg.surface_solref, solimp=cfg.surface_solimp,
    )
    _sub(
        worldbody, "geom", name="table_slab", type="box", size=(tx / 2, ty / 2, cfg.table_thickness / 2 - 0.0005),
        pos=(cfg.table_centre_xy[0], cfg.table_centre_xy[1], -cfg.table_thickness / 2 - 0.0005),
        contype="0", conaffinity="0", rgba=_rgba(cfg.table_rgb), material=MATTE,
    )
    # Ceiling panels: a directional light from above, tilted ~15 deg (towards -x, +y) so that the
    # walls' and objects' sides read darker than the tops (0.4 to 0.55 of their colour), as under room
    # lights. With the headlight's ambient 0.4 (_add_options) a horizontal top gets
    # 0.4 + 0.55 cos 15 deg = 0.93 of its colour: bright colours (yellow's 243) stay below 255 with the
    # noise's gain, so tops render close to their sRGB.
    _sub(worldbody, "light", name="top_light", pos=(0.3, 0, 1.5), dir=_unit((-0.19, 0.19, -1.0)), directional="true",
         castshadow="false", diffuse=(0.55, 0.55, 0.55), specular=(0.3, 0.3, 0.3), ambient=(0.0, 0.0, 0.0))


def _add_tool(tool0: ET.Element, tool: ToolSpec, cfg: SceneConfig) -> None:
    """The press-slip tool on tool0 (a rod from the flange, the pad whose face is at rod_length),
    the pad site and the wrist camera."""
    for inertial in tool0.findall("inertial"):
        tool0.remove(inertial)  # the URDF's massless frame: the tool's geoms give its inertia
    rod_len = tool.rod_length - tool.pad_thickness
    rod_vol = math.pi * tool.rod_radius**2 * rod_len
    pad_vol = math.pi * tool.pad_radius**2 * tool.pad_thickness
    _sub(
        tool0, "geom", name="tool_rod", type="cylinder", size=(tool.rod_radius, rod_len / 2), pos=(0, 0, rod_len / 2),
        mass=cfg.tool_mass * rod_vol / (rod_vol + pad_vol), rgba=(0.7, 0.7, 0.75, 1),
    )
    # the plunger: a slider along tool0's z (toward the pad), 0 = extended, down to -stroke
    plunger = _sub(tool0, "body", name="pad_plunger", pos=(0, 0, 0))
    _sub(plunger, "joint", name=PLUNGER_JOINT, type="slide", axis=(0, 0, 1), range=(-cfg.plunger_stroke_m, 0.0),
         limited="true", damping=cfg.plunger_damping, armature=0.0, solreflimit=cfg.plunger_limit_solref,
         solimplimit=cfg.plunger_limit_solimp)
    if cfg.pad_face_half_m is None:  # a rounded tip (capsule): one contact point on the pressed top, wherever it lands
        shape = dict(type="capsule", size=(tool.pad_radius, tool.pad_thickness / 2 - tool.pad_radius))
    else:
        shape = dict(type="box", size=(cfg.pad_face_half_m, cfg.pad_face_half_m, tool.pad_thickness / 2))
    _sub(
        plunger, "geom", name="tool_pad", **shape,
        pos=(0, 0, tool.rod_length - tool.pad_thickness / 2), mass=cfg.plunger_mass,
        friction=tool.pad_friction, condim=str(cfg.condim), priority=str(cfg.pad_priority),
        solref=cfg.press_solref, solimp=cfg.press_solimp, rgba=(0.1, 0.1, 0.1, 1),
    )
    t_pad = tool.T_tool0_pad()
    # the arm's TCP: the pad face with the plunger extended (a press compresses the plunger above it)
    _sub(tool0, "site", name="pad", pos=t_pad[:3, 3], quat=_quat(t_pad[:3, :3]), size=(0.002,))
    t_cam = cfg.T_tool0_camera
    r_mj = t_cam[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # optical -> MuJoCo camera (looks along -z, y up)
    _sub(
        tool0, "camera", name="wrist_camera", pos=t_cam[:3, 3], quat=_quat(r_mj), fovy=cfg.camera_fovy_deg,
        resolution=f"{cfg.camera_width} {cfg.camera_height}",
    )


def _add_object(worldbody: ET.Element, i: int, shape, pose, rgb: Rgb | None, workspace: Workspace,
                cfg: SceneConfig) -> list[np.ndarray]:
    """Object ``i``: a free body of boxes of colour ``rgb`` (matte), origin at the body centre,
    bottom on the table; returns its keyframe qpos (position, quaternion)."""
    c, h = workspace.cell_size, cfg.object_height
    rgba = _rgba(rgb if rgb is not None else DEFAULT_PALETTE[i % len(DEFAULT_PALETTE)])
    a_vals = [a for a, _ in shape]
    b_vals = [b for _, b in shape]
    ca = (min(a_vals) + max(a_vals)) / 2.0
    cb = (min(b_vals) + max(b_vals)) / 2.0
    t = object_pose_in_base(workspace, shape, pose, h / 2)
    q = _quat(t[:3, :3])
    body = _sub(worldbody, "body", name=f"obj_{i}", pos=t[:3, 3], quat=q)
    _sub(body, "freejoint", name=f"obj_{i}_free")
    n_cells = len(shape)
    for k, (a0, b0, a1, b1) in enumerate(merge_cells(shape)):
        # cell (a, b)'s centre lies at ((a - ca) c, (b - cb) c) in the body frame
        centre = (((a0 + a1) / 2 - ca) * c, ((b0 + b1) / 2 - cb) * c, 0.0)
        half = ((a1 - a0 + 1) * c / 2, (b1 - b0 + 1) * c / 2, h / 2)
        cells = (a1 - a0 + 1) * (b1 - b0 + 1)
        # what the camera sees: the full cells, no physics (a two-colour part: its cap over its core)
        core = cfg.object_core_rgb
        cap = cfg.object_cap_m if core is not None else h
        _sub(body, "geom", name=f"obj_{i}_box{k}", type="box", size=(half[0], half[1], cap / 2),
             pos=(centre[0], centre[1], h / 2 - cap / 2), contype="0", conaffinity="0", mass="0", rgba=rgba,
             material=MATTE)
        if core is not None:
            _sub(body, "geom", name=f"obj_{i}_core{k}", type="box", size=(half[0], half[1], (h - cap) / 2),
                 pos=(centre[0], centre[1], -cap / 2), contype="0", conaffinity="0", mass="0",
                 rgba=_rgba(core), material=MATTE)
        # what collides: the same box with its outer faces pulled in by the clearance, hidden
        lo_a, hi_a, lo_b, hi_b = _outer_sides(shape, a0, b0, a1, b1, cfg.object_clearance_m)
        _sub(
            body, "geom", name=f"obj_{i}_collision{k}", type="box", group=str(COLLISION_GROUP),
            size=(half[0] - (lo_a + hi_a) / 2, half[1] - (lo_b + hi_b) / 2, half[2]),
            pos=(centre[0] + (lo_a - hi_a) / 2, centre[1] + (lo_b - hi_b) / 2, 0.0),
            mass=cfg.object_density * cells * c * c * h if cfg.object_mass is None else cfg.object_mass * cells / n_cells,
            friction=cfg.object_friction, condim=str(cfg.condim),
            solref=cfg.press_solref, solimp=cfg.press_solimp, rgba=rgba,
        )
    return [t[:3, 3], q]


def _add_walls(worldbody: ET.Element, walls, workspace: Workspace, cfg: SceneConfig) -> None:
    """Walls: fixed boxes on the table, in the grid's orientation (wall cells merged into rectangles)."""
    c = workspace.cell_size
    q_grid = _quat(workspace.T_base_grid[:3, :3])
    for k, (i0, j0, i1, j1) in enumerate(merge_cells(walls) if walls else []):
        centre = workspace.grid_to_base(np.array([(i0 + i1 + 1) / 2 * c, (j0 + j1 + 1) / 2 * c, cfg.wall_height / 2]))
        half = ((i1 - i0 + 1) * c / 2, (j1 - j0 + 1) * c / 2, cfg.wall_height / 2)
        _sub(
            worldbody, "geom", name=f"wall_{k}", type="box", size=half, pos=centre, quat=q_grid,
            friction=cfg.wall_friction, condim=str(cfg.condim), rgba=_rgba(cfg.wall_rgb), material=MATTE,
            solref=cfg.surface_solref, solimp=cfg.surface_solimp,
        )


def _add_actuators(root: ET.Element, joints: dict[str, ET.Element], cfg: SceneConfig) -> None:
    """One position actuator per arm joint, within the joint's range and the torque limit."""
    actuator = ET.SubElement(root, "actuator")
    for name, kp, limit in zip(UR3_JOINTS, cfg.kp, cfg.torque_limits):
        joint_range = joints[name].get("range")
        assert joint_range is not None, f"the converted arm's joint {name} has a range"
        lo, hi = (float(v) for v in joint_range.split())
        _sub(
            actuator, "position", name=name, joint=name, kp=kp, dampratio=cfg.dampratio,
            ctrlrange=(lo, hi), forcerange=(-limit, limit), forcelimited="true",
        )
    # the press: a force along the plunger (ctrl in N, pushing the pad out toward the table)
    _sub(actuator, "motor", name=PLUNGER_ACTUATOR, joint=PLUNGER_JOINT, gear=(1,),
         ctrlrange=(0.0, MAX_PRESS_FORCE_N), ctrllimited="true")


def board_texture_path(board: BoardSpec, pixels_per_square: int) -> str:
    """The board's image as a PNG in the cache folder (written once, atomically)."""
    import cv2

    path = cache_dir() / f"charuco_{board.key()}_{pixels_per_square}px.png"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.png")
        if not cv2.imwrite(str(tmp), board.image(pixels_per_square)):
            raise OSError(f"could not write the board texture {tmp}")
        os.replace(tmp, path)
    return str(path)


def _add_board(root: ET.Element, worldbody: ET.Element, board: BoardSpec, t: np.ndarray, cfg: SceneConfig) -> None:
    """The calibration board (lying at ``t``, cfg's T_base_board): a slab on the table and, on its
    face, the textured plane."""
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    _sub(asset, "texture", name="calib_board_tex", type="2d", file=board_texture_path(board, cfg.board_texture_px_per_square))
    _sub(asset, "material", name="calib_board_mat", texture="calib_board_tex", texrepeat=(1, 1), texuniform="false",
         specular=(0,), shininess=(0,), reflectance=(0,))
    # A MuJoCo plane maps its texture with the image's top-left at local (-x, +y), columns along +x
    # and rows along -y: the board frame is the plane's frame turned pi about x, at that corner.
    r_plane = t[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    q = _quat(r_plane)
    up = r_plane[:, 2]
    centre = t[:3, :3] @ board.centre() + t[:3, 3]
    half = (board.width_m / 2, board.height_m / 2)
    _sub(worldbody, "geom", name="calib_board", type="plane", size=(half[0], half[1], 0.01), pos=centre, quat=q,
         material="calib_board_mat", contype="0", conaffinity="0")
    gap = 0.0002  # the slab's top just under the face (no z-fighting)
    thick = max(board.thickness_m - gap, 0.0005)
    margin = 0.01  # a white border round the printed pattern, as on a printed board
    _sub(worldbody, "geom", name="calib_board_slab", type="box", size=(half[0] + margin, half[1] + margin, thick / 2),
         pos=centre - up * (gap + thick / 2), quat=q, rgba=(0.9, 0.9, 0.88, 1))


COLLISION_GROUP = 3  # geom group of the objects' collision boxes: not rendered by default
PLUNGER_JOINT = "pad_plunger"
PLUNGER_ACTUATOR = "pad_press"
MAX_PRESS_FORCE_N = 50.0  # the press actuator's range; the safety limit (max_contact_force) stops the arm first


def _outer_sides(shape, a0: int, b0: int, a1: int, b1: int, clearance: float) -> tuple[float, float, float, float]:
    """How far to pull in each side (-a, +a, -b, +b) of the rectangle of cells a0..a1 x b0..b1:
    ``clearance`` where the side is on the shape's outline (no cell of the shape beyond it)."""
    cells = set(map(tuple, shape))

    def outer(side) -> float:
        return clearance if not any(c in cells for c in side) else 0.0

    return (outer([(a0 - 1, b) for b in range(b0, b1 + 1)]), outer([(a1 + 1, b) for b in range(b0, b1 + 1)]),
            outer([(a, b0 - 1) for a in range(a0, a1 + 1)]), outer([(a, b1 + 1) for a in range(a0, a1 + 1)]))


def build_scene(
    layout: Problem | SceneLayout,
    workspace: Workspace | None = None,
    tool: ToolSpec | None = None,
    config: SceneConfig | None = None,
) -> tuple[mujoco.MjModel, SceneIndex]:
    """Compile the workcell for ``layout`` (a Problem at its initial poses, or a SceneLayout).

    ``workspace`` defaults to the default grid placement with the problem's cell and grid size;
    ``tool`` to ``ToolSpec()``; ``config`` to ``SceneConfig()``.
    """
    layout = _as_layout(layout)
    cfg = config or SceneConfig()
    model = mujoco.MjModel.from_xml_string(scene_xml(layout, workspace, tool, cfg))
    n = layout.problem.num_objects

    def ids(kind, names) -> np.ndarray:
        return np.array([mujoco.mj_name2id(model, kind, nm) for nm in names], dtype=np.int64)

    jnt = ids(mujoco.mjtObj.mjOBJ_JOINT, UR3_JOINTS)
    obj_names = tuple(f"obj_{i}" for i in range(n))
    obj_bodies = ids(mujoco.mjtObj.mjOBJ_BODY, obj_names)
    free = ids(mujoco.mjtObj.mjOBJ_JOINT, [f"obj_{i}_free" for i in range(n)])
    geom_body = model.geom_bodyid
    visual = model.geom_contype == 0
    object_geoms = tuple(np.flatnonzero((geom_body == b) & visual).astype(np.int64) for b in obj_bodies)
    object_collision = tuple(np.flatnonzero((geom_body == b) & ~visual).astype(np.int64) for b in obj_bodies)
    walls = np.array(
        [g for g in range(model.ngeom) if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("wall_")],
        dtype=np.int64,
    )
    index = SceneIndex(
        arm_joint_names=UR3_JOINTS,
        actuator_ids=ids(mujoco.mjtObj.mjOBJ_ACTUATOR, UR3_JOINTS),
        arm_qpos_adr=model.jnt_qposadr[jnt].astype(np.int64),
        arm_dof_adr=model.jnt_dofadr[jnt].astype(np.int64),
        object_names=obj_names,
        object_body_ids=obj_bodies,
        object_qpos_adr=model.jnt_qposadr[free].astype(np.int64),
        object_dof_adr=model.jnt_dofadr[free].astype(np.int64),
        object_geom_ids=object_geoms,
        object_collision_geom_ids=object_collision,
        wall_geom_ids=walls,
        table_geom_id=model.geom("table").id,
        pad_geom_id=model.geom("tool_pad").id,
        rod_geom_id=model.geom("tool_rod").id,
        pad_site_id=model.site("pad").id,
        plunger_actuator_id=model.actuator(PLUNGER_ACTUATOR).id,
        plunger_qpos_adr=int(model.jnt_qposadr[model.joint(PLUNGER_JOINT).id]),
        camera_id=model.camera("wrist_camera").id,
        camera_name="wrist_camera",
        tool0_body_id=model.body("tool0").id,
        home_key_id=model.key("home").id,
        home_q=np.asarray(cfg.home_q, dtype=float),
        intrinsics=CameraIntrinsics.from_fov(cfg.camera_width, cfg.camera_height, cfg.camera_fovy_deg),
        T_tool0_camera=cfg.T_tool0_camera.copy(),
        board_geom_id=model.geom("calib_board").id if cfg.board is not None else -1,
    )
    return model, index
