"""The UR3's kinematic model: forward kinematics, Jacobian, self-collision (pinocchio) and a
tool-down inverse kinematics solver (placo), all in the robot base frame.

Frames. The URDF (example-robot-data's ``ur3_robot.urdf``) has two frames at the robot's foot:
``base_link`` (the URDF root, welded to ``world``) and ``base``, which is ``base_link`` turned by
pi about z (``base_link-base_fixed_joint``, same origin, z up in both). ``base`` is the frame the UR
controller reports TCP poses in (at q = 0 the arm stretches along base -x), so it is the one this
module calls "base" and the one ``workspace.py``'s grid is placed in (the grid lies at base +x,
in front of the robot). Every pose this module takes or returns is in ``base``;
``T_BASE_LINK_BASE`` maps it to the URDF root (a MuJoCo scene that puts ``base_link`` at its world
origin sees base-frame points turned by pi about z; give the robot body a yaw of pi there to make
world = base).

Collision. When pinocchio has its collision module (coal / hpp-fcl, present in pin 3.8.0's
wheel), ``UR3Kinematics`` loads the URDF's STL collision meshes, replaces each by its convex hull
(what MuJoCo collides, so at least as conservative as the simulation), drops ``ee_link``'s 1 cm
dummy cube and checks every non-adjacent link pair (``base_link``/``shoulder_link`` excluded: the
base hull overlaps the shoulder's by construction), plus the tool rod against the arm's first five
links, plus every link except ``base_link`` against the table half-space z <= 0. Without it, a
documented capsule model (``collision_backend == "capsules"``) stands in: segments between the
joint origins with radii larger than the meshes' (conservative).
"""

from __future__ import annotations

import importlib.metadata
import math
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from npmo.calibration.tool import ToolSpec, tool_down_rotation

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
TOOL0 = "tool0"
UR3_TORQUE_LIMITS_NM: tuple[float, ...] = (56.0, 56.0, 28.0, 12.0, 12.0, 12.0)  # datasheet; the URDF's are UR10's
_URDF_RELATIVE = Path("example-robot-data/robots/ur_description/urdf/ur3_robot.urdf")

# base (UR controller frame) in base_link (URDF root): a half turn about z, same origin.
T_BASE_LINK_BASE = np.array([[-1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])
T_BASE_BASE_LINK = T_BASE_LINK_BASE.T.copy()  # its inverse (a pure rotation)


class RobotModelUnavailable(RuntimeError):
    """The UR3 description (example-robot-data) or a needed library is not installed."""


# --------------------------------------------------------------------------------------------
# Locating the URDF


@lru_cache(maxsize=1)
def ur3_package_root() -> Path:
    """The directory that ``package://`` URIs in the URDF resolve against (the cmeel prefix's
    ``share``, holding ``example-robot-data/``): pinocchio's ``package_dirs`` entry, placo's
    ``ROS_PACKAGE_PATH``."""
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        for f in dist.files or ():
            if str(f).replace("\\", "/").endswith(str(_URDF_RELATIVE)):
                urdf = Path(str(dist.locate_file(f))).resolve()
                candidates.append(urdf.parents[len(_URDF_RELATIVE.parts) - 1])
                break
    except importlib.metadata.PackageNotFoundError:
        pass
    for entry in sys.path:  # an unusual install (no RECORD): look beside each site directory
        if entry:
            candidates.append(Path(entry) / "cmeel.prefix" / "share")
    for root in candidates:
        if (root / _URDF_RELATIVE).is_file():
            return root
    raise RobotModelUnavailable(
        "the UR3 description was not found: install example-robot-data (pip install "
        "example-robot-data==6.0.0), which ships "
        "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur3_robot.urdf"
    )


def ur3_urdf_path() -> Path:
    """Path of example-robot-data's ``ur3_robot.urdf`` (``ur3.urdf`` there is an empty stub)."""
    return ur3_package_root() / _URDF_RELATIVE


@lru_cache(maxsize=1)
def _urdf_text_resolved() -> str:
    """The URDF without visual elements and with absolute mesh paths (for placo)."""
    text = ur3_urdf_path().read_text()
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    return text.replace("package://", str(ur3_package_root()) + "/")


# --------------------------------------------------------------------------------------------
# Limits


def _urdf_position_limits() -> tuple[tuple[float, ...], tuple[float, ...]]:
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(ur3_urdf_path()))
    lo, hi = [], []
    for name in JOINT_NAMES:
        jid = model.getJointId(name)
        k = model.joints[jid].idx_q
        lo.append(float(model.lowerPositionLimit[k]))
        hi.append(float(model.upperPositionLimit[k]))
    return tuple(lo), tuple(hi)


@dataclass(frozen=True)
class UR3Limits:
    """Joint limits, in ``JOINT_NAMES`` order, SI units.

    - position: from the URDF (+-2 pi for all joints but the elbow, +-pi for the elbow).
    - velocity: UR3 datasheet, 180 deg/s for base, shoulder, elbow and 360 deg/s for the wrists
      (the URDF's values are old ROS ones).
    - acceleration: not on the datasheet; a conservative default for smooth pushing motions,
      3 rad/s^2 for the three large joints and 6 rad/s^2 for the wrists (UR's own movej default
      is 1.4 rad/s^2; the controller accepts far more).
    - torque: UR3 joint torques, about 56, 56, 28, 12, 12, 12 Nm (the URDF's efforts are UR10's).
    """

    position_lower: tuple[float, ...]
    position_upper: tuple[float, ...]
    velocity: tuple[float, ...] = (math.pi, math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi)
    acceleration: tuple[float, ...] = (3.0, 3.0, 3.0, 6.0, 6.0, 6.0)
    torque: tuple[float, ...] = UR3_TORQUE_LIMITS_NM

    @classmethod
    def from_urdf(cls) -> "UR3Limits":
        lo, hi = _urdf_position_limits()
        return cls(position_lower=lo, position_upper=hi)

    def within_position(self, q, margin: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= np.asarray(self.position_lower) + margin) and np.all(q <= np.asarray(self.position_upper) - margin))


@lru_cache(maxsize=1)
def default_limits() -> UR3Limits:
    return UR3Limits.from_urdf()


# --------------------------------------------------------------------------------------------
# Forward kinematics and collision (pinocchio)

_ARM_LINKS = ("base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
TOOL_ROD_GEOMETRY = "tool_rod"
TABLE_GEOMETRY = "table"
# The rod's collision body starts this far below the flange (the flange face touches wrist_3's
# hull by design) and ends at the pad face.
_ROD_COLLISION_START_M = 0.01


def _as_array4(m) -> np.ndarray:
    return np.asarray(m.homogeneous if hasattr(m, "homogeneous") else m, dtype=float)


class UR3Kinematics:
    """Pinocchio model of the UR3: FK, Jacobian, self- and table collision. Base frame: ``base``.

    ``tool`` (a ``ToolSpec``) adds the tool rod to the collision model and is the default for
    ``fk_pad``. ``collision`` picks the collision model: ``"auto"`` (meshes when pinocchio has
    coal / hpp-fcl, else capsules), ``"meshes"`` (error when unavailable) or ``"capsules"``.
    """

    def __init__(self, tool: ToolSpec | None = None, collision: str = "auto", table_clearance: float = 0.0) -> None:
        import pinocchio as pin

        self._pin = pin
        self.tool = tool if tool is not None else ToolSpec()
        self.limits = default_limits()
        self.model = pin.buildModelFromUrdf(str(ur3_urdf_path()))
        self.data = self.model.createData()
        self._tool0 = self.model.getFrameId(TOOL0)
        self._base = self.model.getFrameId("base")
        for name in JOINT_NAMES:  # the q layout this module assumes: one revolute per joint, in order
            if self.model.joints[self.model.getJointId(name)].idx_q != JOINT_NAMES.index(name):
                raise RobotModelUnavailable(f"unexpected joint order in the URDF at {name}")
        T_bl_b = _as_array4(self.model.frames[self._base].placement)
        if not np.allclose(T_bl_b, T_BASE_LINK_BASE, atol=1e-9):
            raise RobotModelUnavailable("the URDF's base_link -> base transform is not the expected half turn")
        self.table_clearance = float(table_clearance)
        self.collision_backend = "capsules"
        self.collision_unavailable_reason: str | None = None
        if collision not in ("auto", "meshes", "capsules"):
            raise ValueError("collision must be 'auto', 'meshes' or 'capsules'")
        if collision != "capsules":
            try:
                self._build_mesh_collision()
                self.collision_backend = "meshes"
            except Exception as exc:  # no coal / hpp-fcl in this pinocchio build, or no meshes
                self.collision_unavailable_reason = f"{type(exc).__name__}: {exc}"
                if collision == "meshes":
                    raise RobotModelUnavailable(f"mesh collision is unavailable: {self.collision_unavailable_reason}") from exc
        if self.collision_backend == "capsules":
            self._build_capsules()

    # ---- kinematics
    def _q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (6,):
            raise ValueError("q must have 6 joint values (JOINT_NAMES order)")
        return q

    def fk(self, q) -> np.ndarray:
        """``T_base_tool0`` (4 x 4) at joint positions ``q`` (rad, ``JOINT_NAMES`` order)."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, self._q(q))
        m = pin.updateFramePlacement(self.model, self.data, self._tool0)
        return T_BASE_BASE_LINK @ _as_array4(m)

    def fk_pad(self, q, tool: ToolSpec | None = None) -> np.ndarray:
        """``T_base_pad``: the tool's pad frame (``tool0 * T_tool0_pad``)."""
        tool = tool if tool is not None else self.tool
        return self.fk(q) @ tool.T_tool0_pad()

    def jacobian(self, q) -> np.ndarray:
        """6 x 6 Jacobian of tool0 (rows: linear then angular velocity) at tool0's origin,
        expressed in base-frame axes: ``[v; w] = J @ qdot``."""
        pin = self._pin
        q = self._q(q)
        j = pin.computeFrameJacobian(self.model, self.data, q, self._tool0, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        r = T_BASE_BASE_LINK[:3, :3]
        out = np.empty((6, 6))
        out[:3] = r @ j[:3]
        out[3:] = r @ j[3:]
        return out

    # ---- collision models
    def _build_mesh_collision(self) -> None:
        pin = self._pin
        import coal  # noqa: F401  (pin 3.x's collision backend; ImportError -> capsule fallback)

        if not hasattr(pin, "buildGeomFromUrdf"):
            raise RobotModelUnavailable("pinocchio.buildGeomFromUrdf is missing")
        meshes = pin.buildGeomFromUrdf(self.model, str(ur3_urdf_path()), pin.GeometryType.COLLISION, package_dirs=[str(ur3_package_root())])
        gm = pin.GeometryModel()
        names: list[str] = []
        for g in meshes.geometryObjects:
            link = self.model.frames[g.parentFrame].name
            if link not in _ARM_LINKS:  # ee_link's dummy cube
                continue
            verts = np.asarray(g.geometry.vertices(), dtype=float)
            pts = coal.StdVec_Vec3s()
            for v in verts:
                pts.append(v)
            hull = coal.Convex.convexHull(pts, False, "")
            gm.addGeometryObject(pin.GeometryObject(link, g.parentJoint, g.parentFrame, g.placement, hull))
            names.append(link)
        if tuple(names) != _ARM_LINKS:
            raise RobotModelUnavailable(f"unexpected collision links in the URDF: {names}")
        # The tool rod (with its pad) as a cylinder along tool0 z.
        tool = self.tool
        length = tool.rod_length - _ROD_COLLISION_START_M
        radius = max(tool.rod_radius, tool.pad_radius)
        f_tool0 = self.model.frames[self._tool0]
        placement = f_tool0.placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, _ROD_COLLISION_START_M + length / 2]))
        gm.addGeometryObject(pin.GeometryObject(TOOL_ROD_GEOMETRY, f_tool0.parentJoint, self._tool0, placement, coal.Cylinder(radius, length)))
        # The table: the half-space z <= table_clearance (coal: points with n.x <= d are inside).
        gm.addGeometryObject(
            pin.GeometryObject(TABLE_GEOMETRY, 0, 0, pin.SE3.Identity(), coal.Halfspace(np.array([0.0, 0.0, 1.0]), self.table_clearance))
        )
        idx = {g.name: k for k, g in enumerate(gm.geometryObjects)}
        excluded = {frozenset(("base_link", "shoulder_link"))}
        for a, b in zip(_ARM_LINKS, _ARM_LINKS[1:]):
            excluded.add(frozenset((a, b)))
        self._self_pairs: list[tuple[str, str]] = []
        for i, a in enumerate(_ARM_LINKS):
            for b in _ARM_LINKS[i + 1 :]:
                if frozenset((a, b)) not in excluded:
                    self._self_pairs.append((a, b))
        for a in _ARM_LINKS[:5]:
            self._self_pairs.append((a, TOOL_ROD_GEOMETRY))
        self._table_pairs = [(a, TABLE_GEOMETRY) for a in _ARM_LINKS[1:]]
        for a, b in self._self_pairs + self._table_pairs:
            gm.addCollisionPair(pin.CollisionPair(idx[a], idx[b]))
        self.geom_model = gm
        self.geom_data = gm.createData()
        self._n_self = len(self._self_pairs)

    def _build_capsules(self) -> None:
        # Fallback: capsules between joint origins (radii above the meshes' ~0.046 m).
        self._capsules = (  # (name, joint id of segment start, joint id of end or None, radius)
            ("shoulder_link", 1, 2, 0.06),
            ("upper_arm_link", 2, 3, 0.055),
            ("forearm_link", 3, 4, 0.045),
            ("wrist_1_link", 4, 5, 0.045),
            ("wrist_2_link", 5, 6, 0.045),
        )
        self._self_pairs = [("base_link", "forearm_link"), ("base_link", "wrist_1_link"), ("base_link", "wrist_2_link"),
                            ("base_link", "wrist_3_link"), ("shoulder_link", "forearm_link"), ("shoulder_link", "wrist_1_link"),
                            ("shoulder_link", "wrist_2_link"), ("shoulder_link", "wrist_3_link"), ("upper_arm_link", "wrist_1_link"),
                            ("upper_arm_link", "wrist_2_link"), ("upper_arm_link", "wrist_3_link")]
        self._table_pairs = [(a, TABLE_GEOMETRY) for a in _ARM_LINKS[1:]]

    def _capsule_segments(self, q) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, self._q(q))
        pin.updateFramePlacements(self.model, self.data)
        p = [np.asarray(self.data.oMi[k].translation, dtype=float) for k in range(7)]
        segs = {"base_link": (np.array([0.0, 0, 0]), np.array([0.0, 0, 0.10]), 0.07)}
        for name, a, b, r in self._capsules:
            segs[name] = (p[a], p[b], r)
        flange = np.asarray(self.data.oMf[self._tool0].translation, dtype=float)
        segs["wrist_3_link"] = (p[6], flange, 0.045)
        return segs

    # ---- collision queries
    def collisions(self, q) -> list[tuple[str, str]]:
        """The colliding pairs at ``q``: link/link, link/tool_rod and link/table."""
        q = self._q(q)
        if self.collision_backend == "meshes":
            pin = self._pin
            pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, q, False)
            out = []
            for k, pair in enumerate(self.geom_model.collisionPairs):
                if self.geom_data.collisionResults[k].isCollision():
                    out.append((self.geom_model.geometryObjects[pair.first].name, self.geom_model.geometryObjects[pair.second].name))
            return out
        segs = self._capsule_segments(q)
        out = []
        for a, b in self._self_pairs:
            pa, qa, ra = segs[a]
            pb, qb, rb = segs[b]
            if _segment_distance(pa, qa, pb, qb) < ra + rb:
                out.append((a, b))
        for a, _ in self._table_pairs:
            pa, qa, ra = segs[a]
            if min(pa[2], qa[2]) - ra <= self.table_clearance:
                out.append((a, TABLE_GEOMETRY))
        return out

    def self_collision(self, q) -> bool:
        """True when two non-adjacent links, or the tool rod and an arm link, collide at ``q``."""
        return any(TABLE_GEOMETRY not in pair for pair in self.collisions(q))

    def table_collision(self, q) -> bool:
        """True when a link other than ``base_link`` reaches the table (z <= table_clearance)."""
        return any(TABLE_GEOMETRY in pair for pair in self.collisions(q))


def _segment_distance(p1, q1, p2, q2) -> float:
    """Distance between segments p1q1 and p2q2 (closest points by clamped parameters)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c, b = d1 @ r, d1 @ d2
    denom = a * e - b * b
    s = np.clip((b * f - c * e) / denom, 0.0, 1.0) if denom > 1e-12 else 0.0
    t = (b * s + f) / e if e > 1e-12 else 0.0
    if t < 0.0:
        t, s = 0.0, (np.clip(-c / a, 0.0, 1.0) if a > 1e-12 else 0.0)
    elif t > 1.0:
        t, s = 1.0, (np.clip((b - c) / a, 0.0, 1.0) if a > 1e-12 else 0.0)
    return float(np.linalg.norm(p1 + d1 * s - (p2 + d2 * t)))


# --------------------------------------------------------------------------------------------
# Inverse kinematics (placo)


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # (6,), JOINT_NAMES order
    converged: bool
    position_error_m: float  # pad position error
    orientation_error_rad: float  # angle of R_target^T R_pad
    iterations: int
    within_limits: bool = True


def pose_errors(T_actual: np.ndarray, T_target: np.ndarray) -> tuple[float, float]:
    """(position error in m, rotation angle between them in rad)."""
    dp = float(np.linalg.norm(T_actual[:3, 3] - T_target[:3, 3]))
    r = T_target[:3, :3].T @ T_actual[:3, :3]
    c = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    return dp, float(math.acos(c)) if c < 1.0 - 1e-15 else float(np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2)


def home_configuration(tool: ToolSpec | None = None) -> np.ndarray:
    """Elbow up, wrist down: the pad of ``tool`` (default ``ToolSpec()``) vertical (z down, yaw 0)
    0.25 m above the default ``Workspace``'s grid centre (0.37 m in front of the base)."""
    return _home_configuration(tool if tool is not None else ToolSpec()).copy()


HOME_PAD_POSITION = (0.37, 0.0, 0.25)
# An elbow-up, wrist-down seed near home (pan = pi faces base +x: at q = 0 the arm points to -x).
HOME_SEED = (math.pi, -1.3, 1.0, -1.27, -math.pi / 2, -math.pi / 2)


@lru_cache(maxsize=8)
def _home_configuration(tool: ToolSpec) -> np.ndarray:
    ik = ToolDownIK(tool=tool)
    target = np.eye(4)
    target[:3, :3] = tool_down_rotation(0.0)
    target[:3, 3] = HOME_PAD_POSITION
    res = ik.solve(target, np.array(HOME_SEED), max_iterations=300, tolerance=1e-6)
    if not res.converged:
        raise RuntimeError("home configuration: IK did not converge")
    q = res.q
    q.setflags(write=False)
    return q


class ToolDownIK:
    """Placo IK placing the tool's pad frame (tool0 * T_tool0_pad) at a base-frame target.

    One soft frame task on tool0 (position and orientation weight 1), joint position and velocity
    limits (``UR3Limits``) as hard constraints, a weak posture task toward the seed and a weak
    regularisation so an unreachable target stops the arm at the best pose near the seed instead
    of running it into its limits. Each ``solve`` restarts from ``q_seed`` (deterministic: the
    same inputs give the same output). ``dt`` is the solver's integration step: with velocity
    limits on, one iteration moves each joint at most ``velocity * dt``.
    """

    def __init__(
        self,
        tool: ToolSpec | None = None,
        limits: UR3Limits | None = None,
        dt: float = 0.05,
        posture_weight: float = 1e-7,
        regularization: float = 1e-8,
    ) -> None:
        import placo

        self.tool = tool if tool is not None else ToolSpec()
        self.limits = limits if limits is not None else default_limits()
        self.robot = placo.RobotWrapper(str(ur3_urdf_path().parent), placo.Flags.ignore_collisions, _urdf_text_resolved())
        for name, lo, hi, v in zip(JOINT_NAMES, self.limits.position_lower, self.limits.position_upper, self.limits.velocity):
            self.robot.set_joint_limits(name, lo, hi)
            self.robot.set_velocity_limit(name, v)
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self.solver.dt = dt
        self.dt = dt
        self._frame_task = self.solver.add_frame_task(TOOL0, np.eye(4))
        self._frame_task.configure(TOOL0, "soft", 1.0, 1.0)
        self._posture = self.solver.add_joints_task()
        self._posture.configure("posture", "soft", posture_weight)
        self.solver.add_regularization_task(regularization)
        self._T_pad_tool0 = np.linalg.inv(self.tool.T_tool0_pad())
        self._lo = np.asarray(self.limits.position_lower)
        self._hi = np.asarray(self.limits.position_upper)
        self._vmax = np.asarray(self.limits.velocity)

    # ---- state helpers
    def _set_q(self, q: np.ndarray) -> None:
        for name, v in zip(JOINT_NAMES, q):
            self.robot.set_joint(name, float(v))
            self.robot.set_joint_velocity(name, 0.0)
        self.robot.update_kinematics()

    def _get_q(self) -> np.ndarray:
        return np.array([self.robot.get_joint(name) for name in JOINT_NAMES])

    def _pad_pose(self) -> np.ndarray:
        return T_BASE_BASE_LINK @ self.robot.get_T_world_frame(TOOL0) @ self.tool.T_tool0_pad()

    def _set_target(self, T_base_pad_target: np.ndarray, q_posture: np.ndarray) -> np.ndarray:
        target = np.asarray(T_base_pad_target, dtype=float)
        if target.shape != (4, 4):
            raise ValueError("the target must be a 4 x 4 pose")
        self._frame_task.T_world_frame = T_BASE_LINK_BASE @ target @ self._T_pad_tool0
        self._posture.set_joints({n: float(v) for n, v in zip(JOINT_NAMES, q_posture)})
        return target

    def _iterate(self) -> None:
        self.solver.solve(True)
        self.robot.update_kinematics()

    def pad_pose(self, q) -> np.ndarray:
        """``T_base_pad`` at ``q`` by placo's kinematics."""
        self._set_q(np.asarray(q, dtype=float))
        return self._pad_pose()

    # ---- solving
    def solve(
        self,
        T_base_pad_target: np.ndarray,
        q_seed,
        max_iterations: int = 100,
        tolerance: float = 1e-4,
        orientation_tolerance: float | None = None,
        dt: float | None = None,
    ) -> IKResult:
        """Iterate from ``q_seed`` until the pad is within ``tolerance`` m (and
        ``orientation_tolerance`` rad, default ``tolerance``) of the target, the error stops
        shrinking, or ``max_iterations``. ``converged`` also requires the joints within limits."""
        ot = tolerance if orientation_tolerance is None else orientation_tolerance
        q0 = np.asarray(q_seed, dtype=float).reshape(6)
        self.solver.dt = self.dt if dt is None else dt
        self._set_q(q0)
        target = self._set_target(T_base_pad_target, q0)
        pe, oe = pose_errors(self._pad_pose(), target)
        best = pe + oe
        stalled = 0
        it = 0
        while (pe > tolerance or oe > ot) and it < max_iterations:
            self._iterate()
            it += 1
            pe, oe = pose_errors(self._pad_pose(), target)
            if pe + oe < best * (1.0 - 1e-3):
                best, stalled = pe + oe, 0
            else:
                stalled += 1
                if stalled >= 10:
                    break
        q = self._get_q()
        within = bool(np.all(q >= self._lo - 1e-9) and np.all(q <= self._hi + 1e-9))
        return IKResult(q, bool(pe <= tolerance and oe <= ot and within), pe, oe, it, within)

    def first_unreachable(self, targets, q_seed) -> tuple[int, IKResult] | None:
        """Solve along ``targets`` (pad poses, each solve warm from the last): the index and result
        of the first one the pad cannot reach, or None when all are reachable."""
        q = np.asarray(q_seed, dtype=float)
        for k, target in enumerate(targets):
            result = self.solve(target, q, max_iterations=60, tolerance=1e-4, orientation_tolerance=2e-3)
            if not result.converged:
                return k, result
            q = result.q
        return None

    def step(
        self,
        T_base_pad_target: np.ndarray,
        q_current,
        dt: float = 0.002,
        iterations: int = 1,
        qdot_previous=None,
        tolerance: float = 1e-4,
    ) -> IKResult:
        """One streaming tick (e.g. 500 Hz: ``dt = 0.002``) from ``q_current`` toward the target.

        ``iterations`` solver iterations (unit step, limited to one second of joint velocity) give
        the joint displacement ``dq`` toward the target; the tick then moves along it, scaled as a
        whole (the direction is kept) so each joint moves at most ``velocity * dt``. With
        ``qdot_previous`` (the last tick's joint velocity) the velocity also changes by at most
        ``acceleration * dt`` per joint (again by scaling the change as a whole) and is capped to
        ``sqrt(acceleration * |dq|)`` (braking at half the limit) so it stops at the target. Returns the next
        joint reference; ``converged`` tells whether the pad is within ``tolerance`` (m, rad)."""
        q0 = np.asarray(q_current, dtype=float).reshape(6)
        self.solver.dt = 1.0
        self._set_q(q0)
        target = self._set_target(T_base_pad_target, q0)
        for _ in range(max(1, iterations)):
            self._iterate()
        dq = self._get_q() - q0
        v_des = dq / dt
        cap = self._vmax.copy()
        if qdot_previous is not None:
            amax = np.asarray(self.limits.acceleration)
            cap = np.minimum(cap, np.sqrt(amax * np.abs(dq)))  # brake at half the limit: margin
        v_des *= _uniform_scale(v_des, cap)
        if qdot_previous is not None:
            v_prev = np.asarray(qdot_previous, dtype=float).reshape(6)
            dv = v_des - v_prev
            v_des = v_prev + dv * _uniform_scale(dv, amax * dt)
            v_des = np.clip(v_des, -self._vmax, self._vmax)
        q = np.clip(q0 + v_des * dt, self._lo, self._hi)
        self._set_q(q)
        pe, oe = pose_errors(self._pad_pose(), target)
        return IKResult(q, bool(pe <= tolerance and oe <= tolerance), pe, oe, max(1, iterations), True)


def _uniform_scale(v: np.ndarray, cap: np.ndarray) -> float:
    """The largest s <= 1 with |s * v| <= cap for every component."""
    a = np.abs(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(a > cap, cap / np.where(a > 0, a, 1.0), 1.0)
    return float(min(1.0, r.min()))


def pad_target(position, yaw: float = 0.0) -> np.ndarray:
    """``T_base_pad`` with the pad vertical (z down) at ``position``, turned ``yaw`` about base z."""
    t = np.eye(4)
    t[:3, :3] = tool_down_rotation(yaw)
    t[:3, 3] = np.asarray(position, dtype=float)
    return t
