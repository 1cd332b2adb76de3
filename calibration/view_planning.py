"""Planning the flange poses of a hand-eye calibration: diverse, reachable, collision-free, the
board fully in view at each, and a collision-free straight path between consecutive ones.

Candidates are camera poses looking at the board's centre (jittered) from a tilt away from the
board's normal, an azimuth, a distance and a roll about the optical axis, all drawn from a seeded
generator. Through the *nominal* mount (the CAD guess; the calibration measures the real one)
each gives a flange pose and a pad pose. A candidate is kept when

- the board's outline projects inside the image with a margin (which absorbs the nominal mount's
  and the board placement's errors) and no chessboard corner lies behind the tool's rod;
- the pad is inside the safety box and high enough above the board;
- placo's IK reaches it (joints within limits) and the arm, the tool and the table do not collide
  there (the robot model's mesh hulls).

The first view is the most nearly frontal one (it also gives the depth frame for the table);
the others are chosen greedily, each the candidate whose camera orientation is farthest from the
ones already chosen. They are then ordered by a nearest-first tour from the start, and every
segment (the controller's straight Cartesian line with slerped rotation) is checked densely by
warm-started IK and collision queries; a view whose segment fails is swapped for the next most
diverse candidate. The return to the start is checked too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .board import BoardSpec
from .detection import CameraModel, board_in_view
from .errors import CalibrationError
from .handeye import SolverSettings, check_motion
from .robot_model import ToolDownIK, UR3Kinematics
from .tool import ToolSpec
from .transforms import invert, look_at, make_pose, pose_difference


@dataclass(frozen=True)
class ViewPlanSettings:
    count: int = 12
    distance_m: tuple[float, float] = (0.28, 0.40)  # camera to the board's centre
    tilt_deg: tuple[float, float] = (12.0, 32.0)  # optical axis from the board's normal
    roll_deg: float = 50.0  # +- about the optical axis, from the tool's home yaw
    look_at_jitter_m: float = 0.025
    margin_px: float = 35.0
    pad_clearance_m: float = 0.08  # the pad stays this far above the board's face
    pad_box_min: tuple[float, float, float] = (0.15, -0.30, -0.005)  # the safety limits' TCP box
    pad_box_max: tuple[float, float, float] = (0.58, 0.30, 0.40)
    candidates: int = 400
    speed_m_s: float = 0.15  # for the tour's time estimate (and the moves)
    angular_speed_rad_s: float = 0.8
    path_step_m: float = 0.01
    path_step_rad: float = 0.03
    seed: int = 0


@dataclass(frozen=True)
class PlannedView:
    index: int
    T_base_tool0: np.ndarray
    T_base_pad: np.ndarray
    q: np.ndarray  # the joints the tour reaches it with
    tilt_deg: float
    distance_m: float


@dataclass(frozen=True)
class _Candidate:
    T_base_camera: np.ndarray
    T_base_tool0: np.ndarray
    T_base_pad: np.ndarray
    q: np.ndarray
    tilt_deg: float
    distance_m: float


class ViewPlanner:
    def __init__(self, board: BoardSpec, camera: CameraModel, T_tool0_camera_nominal: np.ndarray, tool: ToolSpec | None = None,
                 settings: ViewPlanSettings = ViewPlanSettings(), kinematics: UR3Kinematics | None = None,
                 ik: ToolDownIK | None = None):
        self.board = board
        self.camera = camera
        self.X = np.asarray(T_tool0_camera_nominal, dtype=float)
        self.tool = tool if tool is not None else ToolSpec()
        self.settings = settings
        self.kin = kinematics if kinematics is not None else UR3Kinematics(self.tool)
        self.ik = ik if ik is not None else ToolDownIK(self.tool)
        self._rod = self._rod_points()

    # -- checks --------------------------------------------------------------------------
    def _rod_points(self) -> np.ndarray:
        """Points along the tool (rod and pad) in tool0, with their radius."""
        t = self.tool
        z = np.linspace(0.01, t.rod_length, 48)
        return np.column_stack([np.zeros_like(z), np.zeros_like(z), z, np.full_like(z, max(t.rod_radius, t.pad_radius))])

    def rod_occludes(self, T_camera_board: np.ndarray) -> bool:
        """Whether a chessboard corner lies behind the tool in the image (nominal mount)."""
        t_ct = invert(self.X)
        rod = self._rod[:, :3] @ t_ct[:3, :3].T + t_ct[:3, 3]
        front = rod[:, 2] > 0.005
        if not np.any(front):
            return False
        rod, radius = rod[front], self._rod[front, 3]
        uv_rod = self.camera.project(rod)
        r_px = self.camera.fx * radius / rod[:, 2] + 6.0
        corners = self.board.corners() @ T_camera_board[:3, :3].T + T_camera_board[:3, 3]
        uv = self.camera.project(corners)
        d = np.linalg.norm(uv[:, None, :] - uv_rod[None, :, :], axis=2)
        return bool(np.any(d < r_px[None, :]))

    def _pad_ok(self, T_base_pad: np.ndarray, board_top_z: float) -> bool:
        p = T_base_pad[:3, 3]
        s = self.settings
        return bool(np.all(p >= s.pad_box_min) and np.all(p <= s.pad_box_max) and p[2] >= board_top_z + s.pad_clearance_m)

    def _reach(self, T_base_pad: np.ndarray, q_seed: np.ndarray) -> np.ndarray | None:
        res = self.ik.solve(T_base_pad, q_seed, max_iterations=300, tolerance=1e-4, orientation_tolerance=1e-3)
        if not res.converged or self.kin.collisions(res.q):
            return None
        return res.q

    def segment(self, T_from: np.ndarray, T_to: np.ndarray, q_from: np.ndarray) -> np.ndarray | None:
        """The joints at the end of the straight pad path from ``T_from`` to ``T_to`` (IK warm-started
        along it), or None when some pose on it is unreachable or in collision."""
        s = self.settings
        dist, ang = pose_difference(T_from, T_to)
        n = max(1, int(math.ceil(max(dist / s.path_step_m, ang / s.path_step_rad))))
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T_from[:3, :3], T_to[:3, :3]])))
        q = np.asarray(q_from, dtype=float)
        for k in range(1, n + 1):
            u = k / n
            target = make_pose(slerp([u]).as_matrix()[0], (1 - u) * T_from[:3, 3] + u * T_to[:3, 3])
            res = self.ik.solve(target, q, max_iterations=60, tolerance=1e-4, orientation_tolerance=2e-3)
            if not res.converged or self.kin.collisions(res.q):
                return None
            q = res.q
        return q

    # -- candidates ------------------------------------------------------------------------
    def _candidates(self, T_base_board: np.ndarray, q_start: np.ndarray) -> list[_Candidate]:
        s = self.settings
        rng = np.random.default_rng(s.seed)
        centre = T_base_board[:3, :3] @ self.board.centre() + T_base_board[:3, 3]
        up = -T_base_board[:3, 2]  # the board's z points into the table
        if up[2] < 0.8:
            raise CalibrationError("the board's nominal pose is not face up on the table")
        board_top_z = float(np.max((self.board.outline() @ T_base_board[:3, :3].T + T_base_board[:3, 3])[:, 2]))
        e1 = np.cross(up, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(up, e1)
        # The camera's x axis at the tool's home yaw (tool0 x along base x), before any roll.
        home_x = (np.eye(3) @ self.X[:3, :3])[:, 0]
        home_x = home_x - np.dot(home_x, up) * up
        out: list[_Candidate] = []
        for k in range(s.candidates):
            frontal = k < 8  # a few near-frontal candidates for the reference view
            tilt = math.radians(rng.uniform(0.0, 5.0) if frontal else rng.uniform(*s.tilt_deg))
            azim = rng.uniform(0.0, 2 * math.pi)
            dist = rng.uniform(*s.distance_m)
            roll = math.radians(rng.uniform(-8.0, 8.0) if frontal else rng.uniform(-s.roll_deg, s.roll_deg))
            target = centre + (0 if frontal else 1) * rng.uniform(-s.look_at_jitter_m, s.look_at_jitter_m, 3) * (1, 1, 0)
            view_dir = math.cos(tilt) * up + math.sin(tilt) * (math.cos(azim) * e1 + math.sin(azim) * e2)
            eye = target + dist * view_dir
            hint = Rotation.from_rotvec(roll * up).apply(home_x)
            try:
                T_bc = make_pose(look_at(eye, target, hint), eye)
            except ValueError:
                continue
            T_cb = invert(T_bc) @ T_base_board
            if not board_in_view(T_cb, self.board, self.camera, s.margin_px) or self.rod_occludes(T_cb):
                continue
            T_bt = T_bc @ invert(self.X)
            T_bp = T_bt @ self.tool.T_tool0_pad()
            if not self._pad_ok(T_bp, board_top_z):
                continue
            q = self._reach(T_bp, q_start)
            if q is None:
                continue
            out.append(_Candidate(T_bc, T_bt, T_bp, q, math.degrees(tilt), dist))
        return out

    # -- the plan ------------------------------------------------------------------------
    def plan(self, T_base_board_nominal: np.ndarray, q_start, T_base_pad_start: np.ndarray,
             solver: SolverSettings = SolverSettings()) -> list[PlannedView]:
        """The views, in the order to visit them from (and back to) the start pose."""
        s = self.settings
        q_start = np.asarray(q_start, dtype=float)
        cands = self._candidates(np.asarray(T_base_board_nominal, dtype=float), q_start)
        if len(cands) < max(solver.min_views, 1):
            raise CalibrationError(f"only {len(cands)} of {s.candidates} candidate views see the whole board and are reachable "
                                   "without collision: check the board's nominal pose and the nominal camera mount")
        rots = Rotation.from_matrix(np.stack([c.T_base_camera[:3, :3] for c in cands]))
        tilts = np.array([c.tilt_deg for c in cands])
        ref = int(np.argmin(tilts))
        order = [ref]
        min_d = (rots * rots[ref].inv()).magnitude()
        min_d[ref] = -1
        while len(order) < len(cands):
            nxt = int(np.argmax(min_d))
            if min_d[nxt] < 0:
                break
            order.append(nxt)
            min_d = np.minimum(min_d, (rots * rots[nxt].inv()).magnitude())
            min_d[order] = -1
        chosen = order[: s.count]
        spare = order[s.count:]

        def move_time(a: np.ndarray, b: np.ndarray) -> float:
            d, r = pose_difference(a, b)
            return max(d / s.speed_m_s, r / s.angular_speed_rad_s)

        views: list[PlannedView] = []
        T_cur, q_cur = np.asarray(T_base_pad_start, dtype=float), q_start
        pending = list(chosen)
        first = True
        while pending and len(views) < s.count:
            if first:
                pending.sort(key=lambda i: 0 if i == ref else 1)
            else:
                pending.sort(key=lambda i: move_time(T_cur, cands[i].T_base_pad))
            taken = None
            for i in pending:
                q = self.segment(T_cur, cands[i].T_base_pad, q_cur)
                if q is not None:
                    taken = (i, q)
                    break
            if taken is None:  # none of the chosen is reachable from here: the next most diverse spare
                for i in list(spare):
                    spare.remove(i)
                    q = self.segment(T_cur, cands[i].T_base_pad, q_cur)
                    if q is not None:
                        taken = (i, q)
                        pending.append(i)
                        break
            if taken is None:
                break
            i, q = taken
            pending.remove(i)
            c = cands[i]
            views.append(PlannedView(len(views), c.T_base_tool0, c.T_base_pad, q, c.tilt_deg, c.distance_m))
            T_cur, q_cur = c.T_base_pad, q
            first = False
        # the way back to the start: drop views from the end until it is clear
        while views and self.segment(views[-1].T_base_pad, T_base_pad_start, views[-1].q) is None:
            views.pop()
        if len(views) < solver.min_views:
            raise CalibrationError(f"only {len(views)} views could be joined by collision-free paths; at least "
                                   f"{solver.min_views} are needed (move the board nearer the middle of the reach)")
        check_motion([v.T_base_tool0 for v in views], solver)
        return views
