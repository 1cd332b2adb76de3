"""UR3 model (FK, Jacobian, collision, tool-down IK) and the workspace reachability proof."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("pinocchio")
pytest.importorskip("placo")

from npmo.calibration.reachability import check_workspace, serpentine, workspace_centred  # noqa: E402
from npmo.calibration.robot_model import (  # noqa: E402
    HOME_PAD_POSITION,
    JOINT_NAMES,
    T_BASE_BASE_LINK,
    ToolDownIK,
    UR3Kinematics,
    UR3Limits,
    home_configuration,
    pad_target,
    pose_errors,
    ur3_package_root,
    ur3_urdf_path,
)
from npmo.calibration.tool import ToolSpec, tool_down_rotation  # noqa: E402
from npmo.calibration.workspace import Workspace  # noqa: E402


@pytest.fixture(scope="module")
def kin() -> UR3Kinematics:
    return UR3Kinematics()


@pytest.fixture(scope="module")
def ik() -> ToolDownIK:
    return ToolDownIK()


def _random_q_near_home(rng, n, spread=0.5):
    return [home_configuration() + rng.uniform(-spread, spread, 6) for _ in range(n)]


# ---------------------------------------------------------------- locating and limits


def test_urdf_and_package_root_are_found():
    urdf = ur3_urdf_path()
    assert urdf.name == "ur3_robot.urdf" and urdf.is_file()
    assert (ur3_package_root() / "example-robot-data/robots/ur_description/meshes/ur3/collision/base.stl").is_file()


def test_limits():
    lim = UR3Limits.from_urdf()
    assert len(JOINT_NAMES) == 6
    assert lim.position_lower[2] == pytest.approx(-math.pi) and lim.position_upper[2] == pytest.approx(math.pi)
    assert lim.position_upper[0] == pytest.approx(2 * math.pi)
    assert lim.velocity == pytest.approx((math.pi,) * 3 + (2 * math.pi,) * 3)
    assert lim.torque == (56.0, 56.0, 28.0, 12.0, 12.0, 12.0)
    assert all(a > 0 for a in lim.acceleration)
    assert lim.within_position(np.zeros(6)) and not lim.within_position([0, 0, 3.2, 0, 0, 0])


# ---------------------------------------------------------------- FK and Jacobian


def test_fk_matches_placo(kin, ik):
    rng = np.random.default_rng(0)
    for q in [np.zeros(6), home_configuration()] + [rng.uniform(-3, 3, 6) for _ in range(20)]:
        T = kin.fk(q)
        ik.pad_pose(q)  # sets placo's state to q
        # placo's world is the URDF root base_link; its base -> tool0 is the module's "base" frame.
        assert np.allclose(T, T_BASE_BASE_LINK @ ik.robot.get_T_world_frame("tool0"), atol=1e-9)
        assert np.allclose(T, ik.robot.get_T_a_b("base", "tool0"), atol=1e-9)
        assert np.allclose(kin.fk_pad(q), T @ ToolSpec().T_tool0_pad(), atol=1e-12)


def test_base_frame_is_the_ur_controller_base(kin):
    # At q = 0 the UR arm stretches along the base frame's -x (UR convention), tool0 at
    # (-0.4569, -0.19425, 0.06655) for the UR3.
    assert np.allclose(kin.fk(np.zeros(6))[:3, 3], (-0.4569, -0.19425, 0.06655), atol=1e-6)


def test_jacobian_matches_finite_differences(kin):
    rng = np.random.default_rng(1)
    for q in _random_q_near_home(rng, 5):
        J = kin.jacobian(q)
        T0 = kin.fk(q)
        eps = 1e-7
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = eps
            T1 = kin.fk(q + dq)
            v = (T1[:3, 3] - T0[:3, 3]) / eps
            dR = T1[:3, :3] @ T0[:3, :3].T
            w = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * eps)
            assert np.allclose(J[:3, k], v, atol=1e-5)
            assert np.allclose(J[3:, k], w, atol=1e-5)


def test_home_configuration(kin):
    q = home_configuration()
    T = kin.fk_pad(q)
    assert np.allclose(T[:3, 3], HOME_PAD_POSITION, atol=1e-5)
    assert np.allclose(T[:3, :3], tool_down_rotation(0.0), atol=1e-5)
    assert q[2] > 0.3  # elbow bent (the elbow-up branch), far from singular
    assert not kin.self_collision(q) and not kin.table_collision(q)


# ---------------------------------------------------------------- collision


def test_collision_uses_meshes_here(kin):
    assert kin.collision_backend == "meshes", kin.collision_unavailable_reason


@pytest.mark.parametrize("backend", ["meshes", "capsules"])
def test_self_and_table_collision(kin, backend):
    k = kin if backend == "meshes" else UR3Kinematics(collision="capsules")
    home = home_configuration()
    assert k.collisions(home) == []
    folded = home.copy()
    folded[2] = 3.0  # forearm folded back onto the upper arm
    assert k.self_collision(folded)
    down = home.copy()
    down[1], down[2] = 0.9, 0.0  # straight arm pointing below the shoulder, into the table
    assert k.table_collision(down)


# ---------------------------------------------------------------- IK


def test_ik_round_trip_random_reachable_poses(ik, kin):
    rng = np.random.default_rng(2)
    # Reachable by construction: FK of random joint configurations around home (tilted pads too).
    for q_true in _random_q_near_home(rng, 15, spread=0.4):
        target = kin.fk_pad(q_true)
        res = ik.solve(target, home_configuration())
        assert res.converged, res
        pe, oe = pose_errors(kin.fk_pad(res.q), target)
        assert pe <= 1e-4 and oe <= 1e-4
        assert res.position_error_m == pytest.approx(pe, abs=1e-9)
    # Vertical pads over the grid, random yaw, heights between press and approach (far corners are
    # out of reach much higher up).
    ws = Workspace()
    for _ in range(15):
        p = ws.cell_centre_base(rng.uniform(0, 63), rng.uniform(0, 63), rng.uniform(0.003, 0.06))
        target = pad_target(p, rng.uniform(-math.pi, math.pi))
        res = ik.solve(target, home_configuration())
        assert res.converged, res
        assert res.position_error_m <= 1e-4 and res.orientation_error_rad <= 1e-4
        assert kin.limits.within_position(res.q)


def test_ik_unreachable_target(ik):
    lim = ik.limits
    target = pad_target((1.0, 0.3, 0.2))  # ~1 m from the base axis: out of reach
    res = ik.solve(target, home_configuration(), max_iterations=200)
    assert not res.converged
    assert res.position_error_m > 0.3
    assert np.all(np.isfinite(res.q))
    assert np.all(res.q >= np.asarray(lim.position_lower)) and np.all(res.q <= np.asarray(lim.position_upper))
    # The arm stops stretched toward the target, not wound up against a joint limit.
    assert np.min(np.minimum(res.q - lim.position_lower, np.asarray(lim.position_upper) - res.q)) > 0.3


def test_ik_is_deterministic(ik):
    target = pad_target((0.3, 0.1, 0.05), 0.4)
    a = ik.solve(target, home_configuration())
    ik.solve(pad_target((0.45, -0.1, 0.1)), home_configuration())  # some other solve in between
    b = ik.solve(target, home_configuration())
    assert np.array_equal(a.q, b.q) and a.iterations == b.iterations


def test_step_is_velocity_limited_and_converges(ik, kin):
    dt = 0.002
    q = home_configuration()
    target = pad_target((0.30, 0.08, 0.10))
    vmax = np.asarray(ik.limits.velocity) * dt
    qdot = np.zeros(6)
    amax = np.asarray(ik.limits.acceleration) * dt
    for _ in range(1500):  # 3 s at 500 Hz
        res = ik.step(target, q, dt=dt, qdot_previous=qdot)
        dq = res.q - q
        assert np.all(np.abs(dq) <= vmax + 1e-12)
        assert np.all(np.abs(dq / dt - qdot) <= amax + 1e-9)
        qdot = dq / dt
        q = res.q
        if res.converged:
            break
    assert res.converged
    pe, _ = pose_errors(kin.fk_pad(q), target)
    assert pe <= 1e-4


# ---------------------------------------------------------------- reachability


def test_serpentine_order():
    assert serpentine([(1, 0), (0, 1), (0, 0), (1, 1)]) == [(0, 0), (0, 1), (1, 1), (1, 0)]


def test_default_workspace_is_fully_reachable(ik, kin):
    """THE PROOF: every cell of the default 64 x 64 grid of 4.5 mm cells (0.37 m in front of the
    base) is reachable with the pad vertical at the press (3 mm) and approach (0.06 m) heights,
    joints within limits, no self-collision, no link on the table. Full check (~5 s here)."""
    rep = check_workspace(Workspace(), ToolSpec(), ik=ik, kinematics=kin)
    assert rep.checked == 64 * 64 * 2
    assert rep.all_reachable, rep.to_dict()["unreachable"][:10]
    assert rep.worst_position_error_m <= 1e-4 and rep.worst_orientation_error_rad <= 0.01
    assert rep.collision_backend == "meshes"
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["reachable_count"] == 8192 and d["unreachable"] == []


def test_5mm_grid_does_not_fit(ik, kin):
    """A 64 x 64 grid of 5 mm cells centred 0.365 m in front of the base is too big: its inner
    edge folds the elbow into self-collision and its far corners are out of reach at the
    approach height. Subsampled (border rows and columns plus the middle row) to stay fast."""
    ws = workspace_centred(0.365, 0.005)
    cells = {(i, j) for i in (0, 1, 31, 62, 63) for j in range(64)} | {(i, j) for i in range(64) for j in (0, 1, 62, 63)}
    rep = check_workspace(ws, ToolSpec(), cells=cells, ik=ik, kinematics=kin)
    assert not rep.all_reachable
    reasons = {u.reason for u in rep.unreachable}
    assert "self_collision" in reasons and "ik" in reasons
    assert 0.9 < rep.fraction_reachable < 1.0
    assert all(u.i in (0, 62, 63) for u in rep.unreachable)  # inner edge and far corners only
