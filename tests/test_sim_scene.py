"""The simulated workcell: the UR3 conversion, the scene's layout, its physics and its wrist camera."""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.calibration.robot_model import UR3Kinematics  # noqa: E402
from npmo.calibration.tool import ToolSpec  # noqa: E402
from npmo.drivers.types import CameraIntrinsics  # noqa: E402
from npmo.calibration.workspace import Workspace, object_pose_in_base  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.sim_backend import ur3_mjcf  # noqa: E402
from npmo.sim_backend.scene import (  # noqa: E402
    PLUNGER_JOINT,
    SceneConfig,
    SceneLayout,
    build_scene,
    merge_cells,
)

L_SHAPE = [(0, 0), (1, 0), (2, 0), (2, 1)]  # an L: notched bounding box
T_SHAPE = [(0, 0), (0, 1), (0, 2), (1, 1)]
SQUARE = [(a, b) for a in range(3) for b in range(3)]
BAR = [(0, b) for b in range(5)]
WALLS = [(5, j) for j in range(10, 20)] + [(6, 10), (7, 10), (60, 60), (60, 61), (61, 60), (61, 61)]


def _fixture_problem() -> Problem:
    shapes = [SQUARE, L_SHAPE, T_SHAPE, BAR]
    initial = [(20, 20, 0), (40, 40, 3), (30, 50, 6), (45, 15, 0)]
    target = [(20, 40, 0), (40, 20, 0), (50, 50, 0), (15, 45, 0)]
    return Problem(shapes=shapes, initial=initial, target=target, walls=WALLS)


def _many_objects(n: int = 20) -> Problem:
    shapes, initial, target = [], [], []
    kinds = [SQUARE, L_SHAPE, T_SHAPE, BAR]
    for k in range(n):
        x, y = 6 + 10 * (k % 5), 6 + 10 * (k // 5)
        shapes.append(kinds[k % 4])
        initial.append((x, y, (3 * k) % 24))
        target.append((x, y, 0))
    return Problem(shapes=shapes, initial=initial, target=target, walls=[(62, j) for j in range(64)])


@pytest.fixture(scope="module")
def scene():
    model, index = build_scene(_fixture_problem())
    return model, index


def _home_data(model, index) -> mujoco.MjData:
    data = mujoco.MjData(model)
    index.reset_home(model, data)
    return data


# -- the UR3 -----------------------------------------------------------------------------------
def _pinocchio_tool0(qs):
    pin = pytest.importorskip("pinocchio")
    pmodel = pin.buildModelFromUrdf(str(ur3_mjcf.ur3_urdf_path()))
    pdata = pmodel.createData()
    fid = pmodel.getFrameId("tool0")
    names = [pmodel.names[j] for j in range(1, pmodel.njoints)]
    assert tuple(names) == ur3_mjcf.UR3_JOINTS
    out = []
    for q in qs:
        pin.framesForwardKinematics(pmodel, pdata, np.asarray(q, dtype=float))
        out.append(pdata.oMf[fid].homogeneous.copy())
    return out


def _configs():
    rng = np.random.default_rng(3)
    return [np.zeros(6), np.array(SceneConfig().home_q)] + [rng.uniform(-math.pi, math.pi, 6) for _ in range(4)]


def test_bare_ur3_mjcf_tool0_matches_pinocchio():
    xml = ur3_mjcf.ur3_mjcf()
    assert "package://" not in xml and ".dae" not in xml
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.nu == 0 and model.njnt == 6
    body = model.body("tool0").id
    assert model.body("ee_link").geomnum == 0  # the dummy cube is gone
    data = mujoco.MjData(model)
    qs = _configs()
    for q, t_pin in zip(qs, _pinocchio_tool0(qs)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.xpos[body], t_pin[:3, 3], atol=1e-9)
        np.testing.assert_allclose(data.xmat[body].reshape(3, 3), t_pin[:3, :3], atol=1e-9)


def test_scene_tool0_matches_the_robot_model(scene):
    """The scene's world is the robot's base frame, as calibration's kinematics (and the UR
    controller) use it: base_link turned pi about z."""
    model, index = scene
    data = mujoco.MjData(model)
    qs = _configs()
    kin = UR3Kinematics()
    for q, t_pin in zip(qs, [kin.fk(q) for q in qs]):
        data.qpos[index.arm_qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(index.T_base_tool0(data), t_pin, atol=1e-9)
        # the pad site sits rod_length along tool0 z
        np.testing.assert_allclose(data.site_xpos[index.pad_site_id], (t_pin @ ToolSpec().T_tool0_pad())[:3, 3], atol=1e-9)


def test_ur3_mjcf_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("NPMO_CACHE_DIR", str(tmp_path))
    first = ur3_mjcf.ur3_mjcf()
    files = list(tmp_path.glob("ur3_*.xml"))
    assert len(files) == 1 and files[0].read_text() == first
    t0 = time.perf_counter()
    assert ur3_mjcf.ur3_mjcf() == first
    assert time.perf_counter() - t0 < 0.05


# -- the layout --------------------------------------------------------------------------------
def test_merge_cells_covers_exactly():
    for cells in (SQUARE, L_SHAPE, T_SHAPE, BAR, WALLS, [(0, 0), (0, 2), (1, 0), (1, 1), (1, 2)]):
        rects = merge_cells(cells)
        covered = [(a, b) for a0, b0, a1, b1 in rects for a in range(a0, a1 + 1) for b in range(b0, b1 + 1)]
        assert sorted(covered) == sorted(set(cells))  # disjoint, and exactly the cells
    assert len(merge_cells(SQUARE)) == 1 and len(merge_cells(BAR)) == 1 and len(merge_cells(L_SHAPE)) == 2


def test_scene_contents(scene):
    model, index = scene
    problem = _fixture_problem()
    cfg = SceneConfig()
    assert model.nu == 7 and len(index.object_body_ids) == problem.num_objects  # six joints and the press
    # the pad's plunger: a slide along the tool's axis with its stroke, driven by a force (N)
    plunger = model.joint(PLUNGER_JOINT)
    np.testing.assert_allclose(plunger.range, (-cfg.plunger_stroke_m, 0.0))
    assert model.actuator_trntype[index.plunger_actuator_id] == mujoco.mjtTrn.mjTRN_JOINT
    assert model.actuator_gainprm[index.plunger_actuator_id, 0] == 1.0 and model.actuator_biasprm[index.plunger_actuator_id, 1] == 0.0
    assert model.geom_bodyid[index.pad_geom_id] == model.body("pad_plunger").id
    assert model.opt.timestep == pytest.approx(0.002)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.noslip_iterations == 5 and model.opt.impratio == pytest.approx(1.0)
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (640, 480)
    np.testing.assert_allclose(model.actuator_forcerange[index.actuator_ids], np.c_[-np.array(cfg.torque_limits), cfg.torque_limits])
    np.testing.assert_allclose(model.actuator_gainprm[index.actuator_ids, 0], cfg.kp)
    np.testing.assert_allclose(model.dof_armature[index.arm_dof_adr], 0.1)
    assert model.body_gravcomp[model.body("wrist_3_link").id] == 1.0
    pad = index.pad_geom_id
    assert model.geom_priority[pad] == 1 and model.geom_condim[pad] == 4
    np.testing.assert_allclose(model.geom_friction[pad], ToolSpec().pad_friction)
    np.testing.assert_allclose(model.geom_solimp[pad], cfg.press_solimp)
    # objects: boxes whose total volume is the cells' and whose mass is the configured one
    c, h = problem.cell_size, cfg.object_height
    for i, shape in enumerate(problem.shapes):
        geoms = index.object_geom_ids[i]
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, index.object_body_ids[i]) == f"obj_{i}"
        assert len(geoms) == len(merge_cells(shape))
        sizes = model.geom_size[geoms]
        assert np.prod(2 * sizes, axis=1).sum() == pytest.approx(len(shape) * c * c * h)
        assert model.body_mass[index.object_body_ids[i]] == pytest.approx(cfg.object_mass)
        # the colliding twins: as many, each no larger, the outline pulled in by the clearance
        hits = index.object_collision_geom_ids[i]
        assert len(hits) == len(geoms) and np.all(model.geom_size[hits] <= sizes + 1e-12)
        assert np.all(model.geom_contype[geoms] == 0) and np.all(model.geom_contype[hits] == 1)
        bbox = lambda gs: (np.min(model.geom_pos[gs, :2] - model.geom_size[gs, :2], axis=0),  # noqa: E731
                           np.max(model.geom_pos[gs, :2] + model.geom_size[gs, :2], axis=0))
        (lo_v, hi_v), (lo_c, hi_c) = bbox(geoms), bbox(hits)
        np.testing.assert_allclose(lo_c - lo_v, cfg.object_clearance_m, atol=1e-9)
        np.testing.assert_allclose(hi_v - hi_c, cfg.object_clearance_m, atol=1e-9)
    # walls: merged boxes covering the wall cells, on the table
    wall_area = sum(4 * model.geom_size[g, 0] * model.geom_size[g, 1] for g in index.wall_geom_ids)
    assert wall_area == pytest.approx(len(WALLS) * c * c)
    assert len(index.wall_geom_ids) == len(merge_cells(WALLS)) < len(WALLS)
    assert all(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g).startswith("wall_") for g in index.wall_geom_ids)


def test_objects_start_at_their_grid_poses(scene):
    model, index = scene
    problem = _fixture_problem()
    data = _home_data(model, index)
    ws = Workspace()
    for i, (shape, pose) in enumerate(zip(problem.shapes, problem.initial)):
        np.testing.assert_allclose(index.object_pose(data, i), object_pose_in_base(ws, shape, pose, SceneConfig().object_height / 2), atol=1e-9)
    np.testing.assert_allclose(index.arm_q(data), SceneConfig().home_q)
    # at home nothing touches but objects resting on the table
    for con in data.contact[: data.ncon]:
        assert index.table_geom_id in (con.geom1, con.geom2)


def test_layout_poses_and_rotated_workspace():
    problem = _fixture_problem()
    poses = [(22, 20, 0), (40, 38, 5), (30, 50, 0), (45, 17, 12)]
    t = Workspace().T_base_grid.copy()
    yaw = 0.3
    t[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    ws = Workspace(T_base_grid=t)
    model, index = build_scene(SceneLayout(problem, poses), ws)
    data = _home_data(model, index)
    for i, (shape, pose) in enumerate(zip(problem.shapes, poses)):
        np.testing.assert_allclose(index.object_pose(data, i), object_pose_in_base(ws, shape, pose, SceneConfig().object_height / 2), atol=1e-9)
    with pytest.raises(ValueError):
        build_scene(problem, Workspace(cell_size=0.005))


def test_box_geometry_matches_cells(scene):
    model, index = scene
    problem = _fixture_problem()
    data = _home_data(model, index)
    ws = Workspace()
    # at r = 0 each of the shape's cells is a grid cell of the footprint: its centre lies in a box
    i = 3  # the bar, placed at r = 0
    shape, (x, y, _) = problem.shapes[i], problem.initial[i]
    a_min, b_min = min(a for a, _ in shape), min(b for _, b in shape)
    ca = (a_min + max(a for a, _ in shape)) / 2
    cb = (b_min + max(b for _, b in shape)) / 2
    for a, b in shape:
        cell = (x + math.floor(a - ca + 1e-6), y + math.floor(b - cb + 1e-6))
        p = ws.cell_centre_base(*cell, z=SceneConfig().object_height / 2)
        inside = False
        for g in index.object_geom_ids[i]:
            local = data.geom_xmat[g].reshape(3, 3).T @ (p - data.geom_xpos[g])
            inside |= bool(np.all(np.abs(local) < model.geom_size[g] - 1e-9))
        assert inside, (a, b)


# -- physics -----------------------------------------------------------------------------------
def test_objects_settle_without_drift(scene):
    model, index = scene
    data = _home_data(model, index)
    start = [index.object_pose(data, i) for i in range(len(index.object_body_ids))]
    # drop object 1 (the L) from 5 mm above the table
    data.qpos[index.object_qpos_adr[1] + 2] += 0.005
    mujoco.mj_forward(model, data)
    for _ in range(int(round(1.0 / model.opt.timestep))):
        mujoco.mj_step(model, data)
    for i, t0 in enumerate(start):
        t1 = index.object_pose(data, i)
        assert np.linalg.norm(t1[:3, 3] - t0[:3, 3]) < 1e-3, i
        # soft contacts share an uneven load unevenly: the T (a 3-cell and a 1-cell box) settles
        # tilted by ~2.6 mrad (~35 um across it), then stays put
        assert np.arccos(np.clip((np.trace(t0[:3, :3].T @ t1[:3, :3]) - 1) / 2, -1, 1)) < 5e-3, i
    assert np.abs(data.qvel[index.object_dof_adr[1] : index.object_dof_adr[1] + 6]).max() < 1e-3


def test_arm_holds_configurations(scene):
    model, index = scene
    data = _home_data(model, index)
    for q in (index.home_q, index.home_q + np.array([0.2, -0.1, 0.15, -0.1, 0.2, -0.3])):
        data.qpos[index.arm_qpos_adr] = q
        data.qvel[index.arm_dof_adr] = 0
        data.ctrl[index.actuator_ids] = q
        for _ in range(500):
            mujoco.mj_step(model, data)
        assert np.abs(index.arm_q(data) - q).max() < 1e-3


# -- the wrist camera --------------------------------------------------------------------------
def test_intrinsics():
    k = CameraIntrinsics.from_fov(640, 480, 54.0)
    assert k.fx == pytest.approx(240 / math.tan(math.radians(27)))
    assert (k.cx, k.cy) == (319.5, 239.5)
    _, index = build_scene(_fixture_problem(), config=SceneConfig(camera_width=320, camera_height=240))
    assert index.intrinsics.width == 320 and index.fy == pytest.approx(120 / math.tan(math.radians(27)))


def _renderer(model):
    # The set-up installs Mesa's EGL; without it this fails loudly rather than skipping.
    return mujoco.Renderer(model, 480, 640)


def test_depth_of_the_table(scene):
    model, index = scene
    data = _home_data(model, index)
    k = index.intrinsics
    # home looks straight down; a tilted wrist checks the intrinsics and the image orientation
    for dq in (np.zeros(6), np.array([0.0, 0.0, 0.0, 0.12, -0.08, 0.3])):
        data.qpos[index.arm_qpos_adr] = index.home_q + dq
        mujoco.mj_forward(model, data)
        renderer = _renderer(model)
        try:
            renderer.update_scene(data, camera=index.camera_name)
            renderer.enable_depth_rendering()
            depth = renderer.render().copy()
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            seg = renderer.render().copy()
        finally:
            renderer.close()
        assert depth.shape == (480, 640)
        t = index.T_base_camera(data)
        v, u = np.mgrid[0 : k.height, 0 : k.width]
        rays = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u, dtype=float)], axis=-1)
        down = rays @ t[:3, :3].T
        analytic = -t[2, 3] / down[..., 2]  # planar z where the ray meets z = 0
        table = (seg[..., 0] == index.table_geom_id) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
        assert table.mean() > 0.5
        err = np.abs(depth[table] - analytic[table])
        assert err.max() < 2e-3, err.max()
        # objects stand out of the table by their height
        obj = (seg[..., 0] == index.object_geom_ids[0][0]) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
        if not dq.any():
            assert obj.any()
            assert np.median(analytic[obj] - depth[obj]) == pytest.approx(SceneConfig().object_height, abs=2e-3)


def test_twenty_objects_build_fast():
    problem = _many_objects(20)
    build_scene(problem)  # warm the UR3 cache
    t0 = time.perf_counter()
    model, index = build_scene(problem)
    elapsed = time.perf_counter() - t0
    assert len(index.object_body_ids) == 20 and model.nbody >= 20 + 10
    assert elapsed < 2.0, elapsed


def test_sleep_option_keeps_objects_and_arm_behaving():
    model, index = build_scene(_many_objects(20), config=SceneConfig(sleep=True))
    assert model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP
    data = _home_data(model, index)
    start = [index.object_pose(data, i)[:3, 3] for i in range(20)]
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert max(np.linalg.norm(index.object_pose(data, i)[:3, 3] - p) for i, p in enumerate(start)) < 1e-3
    q = index.home_q + 0.05  # the actuated arm never sleeps: it follows a new command
    data.ctrl[index.actuator_ids] = q
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert np.abs(index.arm_q(data) - q).max() < 1e-3


def test_laminate_tiles_are_two_colour_a_cap_of_their_colour_on_a_white_core():
    """What the camera sees of a laminate tile: its colour in the top 2 mm, its core below (and on
    its underside); physics is unchanged (the visual boxes have no mass and collide with nothing)."""
    problem = Problem(shapes=[((0, 0), (1, 0))], initial=[(10, 10, 0)], target=[(20, 20, 0)])
    cfg = SceneConfig.laminate_tiles()
    model, _ = build_scene(problem, config=cfg)
    cap = model.geom(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obj_0_box0"))
    core = model.geom(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obj_0_core0"))
    h = cfg.object_height
    assert math.isclose(2 * cap.size[2], cfg.object_cap_m) and math.isclose(cap.pos[2] + cap.size[2], h / 2)
    assert math.isclose(2 * core.size[2], h - cfg.object_cap_m) and math.isclose(core.pos[2] - core.size[2], -h / 2)
    assert tuple(np.round(core.rgba[:3] * 255).astype(int)) == cfg.object_core_rgb
    assert cap.contype == core.contype == 0 and cap.conaffinity == core.conaffinity == 0
    one_colour, _ = build_scene(problem, config=SceneConfig())
    assert mujoco.mj_name2id(one_colour, mujoco.mjtObj.mjOBJ_GEOM, "obj_0_core0") == -1
    with pytest.raises(ValueError, match="cap"):
        SceneConfig.laminate_tiles(object_cap_m=0.006)
