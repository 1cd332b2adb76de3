"""Perception on MuJoCo-rendered depth with the SR300-like noise: geometry, poses, identities, diagnostics."""

from __future__ import annotations

import math
import os
from dataclasses import replace

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.drivers.types import DepthFrame  # noqa: E402
from npmo.perception.camera_pose import CameraPoseFromArm  # noqa: E402
from npmo.perception.evaluation import congruent, score_layout  # noqa: E402
from npmo.perception.height_map import (OBJECT_HEIGHT_M, WALL_HEIGHT_M, build_height_map, camera_to_grid,  # noqa: E402
                                        deproject)
from npmo.perception.kernels import BinLimits, GridProjection, PixelHeights, bin_flat_points  # noqa: E402
from npmo.perception.layout import checked_layout  # noqa: E402
from npmo.perception.pipeline import PerceptionConfig, Perceiver  # noqa: E402
from npmo.perception.result import DiagnosticKind  # noqa: E402
from npmo.perception.templates import shape_templates  # noqa: E402
from npmo.policies.footprint import footprint_offsets_reference  # noqa: E402
from npmo.policies.generator import generate_problem  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.sim_backend.depth_noise import DepthNoise  # noqa: E402
from npmo.sim_backend.scene import SceneConfig  # noqa: E402
from npmo.sim_backend.sim_camera import SimDepthCamera  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402


def rect(w, h):
    return tuple((a, b) for a in range(w) for b in range(h))


L_SHAPE = ((0, 0), (1, 0), (2, 0), (2, 1))


class Scene:
    """A workcell, its noisy frame from home, the camera pose from the arm's joints, the truth."""

    _cam_pose = None

    def __init__(self, problem: Problem, poses=None, seed: int = 0, noise: DepthNoise = DepthNoise(),
                 config: SceneConfig | None = None):
        self.cell = SimWorkcell.build(problem, poses, config=config)
        self.problem = problem
        if Scene._cam_pose is None:
            Scene._cam_pose = CameraPoseFromArm(self.cell.config.T_tool0_camera)
        self.noise, self.seed = noise, seed
        self.frame = self.read()
        self.T_base_cam = Scene._cam_pose(self.cell.index.arm_q(self.cell.data))

    def read(self) -> DepthFrame:
        with SimDepthCamera(self.cell, noise=self.noise, seed=self.seed) as cam:
            return cam.read()

    def truth(self):
        return self.cell.ground_truth().poses


@pytest.fixture(scope="module")
def generated():
    return _generated_scenes()


@pytest.fixture(scope="module")
def rotated():
    shapes = [rect(4, 3), rect(5, 2), L_SHAPE, rect(3, 3), rect(6, 1), rect(2, 2)]
    initial = [(12, 12, 3), (12, 40, 7), (30, 20, 10), (30, 48, 4), (50, 14, 15), (50, 44, 20)]
    target = [(5, 5, 0), (5, 20, 0), (5, 35, 0), (5, 50, 0), (20, 5, 0), (20, 20, 0)]
    p = Problem(shapes=shapes, initial=initial, target=target, walls=[(40, j) for j in range(28, 38)])
    return Scene(p, seed=5)


def test_camera_pose_from_the_arm_matches_the_simulated_camera(generated):
    s = generated[0]
    assert np.allclose(s.T_base_cam, s.frame.T_base_camera, atol=1e-6)


def test_deprojected_table_is_flat_and_the_fitted_plane_agrees_with_calibration(generated):
    s = generated[0]
    result = Perceiver(s.problem, s.cell.workspace).perceive(s.frame, s.T_base_cam)
    assert result.plane.fitted
    assert abs(result.plane.height_at_origin_m) < 0.001 and np.degrees(result.plane.tilt_rad) < 0.2
    pts = deproject(s.frame.depth, s.frame.intrinsics, camera_to_grid(s.cell.workspace.T_base_grid, s.T_base_cam), 4)
    table = pts[np.abs(pts[:, 2]) < 0.01]
    assert len(table) > 0.5 * len(pts) and abs(np.median(table[:, 2])) < 0.0005


def test_templates_match_footprints_at_rotation_zero_and_know_symmetries():
    for shape in (rect(4, 3), rect(1, 1), rect(3, 3), L_SHAPE, rect(6, 1)):
        t = shape_templates(shape)
        off, cov = t.cells(0)
        assert sorted(map(tuple, off.tolist())) == footprint_offsets_reference(shape, 0)
        assert np.allclose(cov, 1.0)
        assert abs(t.cells(5)[1].sum() - len(shape)) < 0.1 * len(shape) + 0.1
    assert shape_templates(rect(4, 3)).step == 12
    assert shape_templates(rect(3, 3)).step == 6
    assert shape_templates(L_SHAPE).step == 24
    assert congruent(rect(3, 1), rect(1, 3)) and not congruent(rect(4, 3), rect(3, 4)) and not congruent(rect(2, 3), L_SHAPE)


def _generated_scenes(config: SceneConfig | None = None) -> list[Scene]:
    out = []
    for k, n in enumerate((5, 12, 20)):
        p = generate_problem(n, np.random.default_rng([11, n, k]))
        out.append(Scene(p, seed=k, config=config))
    return out


def _check_generated(scenes, config: PerceptionConfig = PerceptionConfig()) -> None:
    for s in scenes:
        result = Perceiver(s.problem, s.cell.workspace, config).perceive(s.frame, s.T_base_cam)
        score = score_layout(s.problem, result.poses, s.truth())
        assert score.exact >= 0.9 * score.objects, (score, result.summary())
        assert score.swaps == 0 and score.missing == 0
        assert score.iou >= 0.95
        assert not result.of_kind(DiagnosticKind.MISSING)


def test_generated_layouts_poses_and_identities(generated):
    _check_generated(generated)


def test_the_config_follows_the_object_height():
    """Every height threshold comes from the objects' (and walls') height; the defaults are the workcell's."""
    assert (OBJECT_HEIGHT_M, WALL_HEIGHT_M) == (SceneConfig().object_height, SceneConfig().wall_height)
    assert PerceptionConfig() == PerceptionConfig.for_object_height(OBJECT_HEIGHT_M)
    for h in (0.01, 0.015, 0.03, 0.04):
        c = PerceptionConfig.for_object_height(h)
        assert c.object_height_m == h and c.height.top_height_m == pytest.approx(h / 2)
        # the table (its fit, the depth margins) below the top height; tops up to the wall-face height
        assert (c.free_margin_m < c.plane.window_m <= c.height.top_height_m < h < c.height.wall_face_m < WALL_HEIGHT_M
                < c.height.max_height_m)
    with pytest.raises(ValueError, match="lower than the walls"):
        PerceptionConfig.for_object_height(WALL_HEIGHT_M)


@pytest.mark.parametrize("height", [0.01, 0.04])
def test_other_object_heights_with_their_config(height):
    _check_generated(_generated_scenes(SceneConfig(object_height=height)), PerceptionConfig.for_object_height(height))


def test_pixels_beside_dropped_ones_are_flat_but_not_one_between_two():
    """The camera drops most pixels at a depth edge; the top pixels beside them still count (a bar one
    cell wide keeps its middle rows), a lone pixel between two dropped ones does not."""
    n = 9
    h = np.full((n, n), 0.015, np.float32)
    h[:, 7:] = 0.0  # the table beyond a top's edge
    z = np.ones((n, n), np.float32)
    z[2, :] = 0.0  # a dropped row
    z[5, 3] = z[7, 3] = 0.0  # pixel (6, 3) between two dropped ones
    h[z == 0] = 0.4  # an invalid pixel's height is the camera's (depth 0)
    idx, zero = np.arange(n, dtype=np.float32), np.zeros(n, np.float32)
    bins = bin_flat_points(PixelHeights(h, z), GridProjection(idx, zero, np.float32(0.5), zero, idx, np.float32(0.5), n),
                           BinLimits(np.float32(0.003), np.float32(0.0075), np.float32(0.0325),
                                     np.zeros(n * n, np.bool_)))  # pixel (r, c) -> cell (r, c)
    top, low = bins.top.reshape(n, n), bins.low.reshape(n, n)
    assert top[1, :6].all() and top[3, :6].all(), "top pixels beside the dropped row"
    assert top[6, 3] == 0 and top[6, 2] == 1 and top[6, 4] == 1
    assert not top[:, 6].any() and not low[:, 7].any(), "the edge is still steep"
    assert low[:, 8].sum() == n - 1


def test_object_partly_hidden_behind_a_wall_is_found():
    """Just behind a 5 cm wall the camera does not see the near row of a 2-cell-wide bar 1.5 cm tall; the
    cells where its top would be hidden say nothing, so the visible row places it."""
    shapes = [rect(11, 2), rect(3, 3), rect(4, 1)]
    p = Problem(shapes=shapes, initial=[(52, 5, 0), (20, 30, 0), (40, 40, 0)], target=[(5, 20, 0), (5, 35, 0), (5, 50, 0)],
                walls=[(47, j) for j in range(7, 16)] + [(i, 7) for i in range(48, 58)])
    s = Scene(p, seed=7)
    ws = s.cell.workspace
    hm = build_height_map(s.frame.depth, s.frame.intrinsics, camera_to_grid(ws.T_base_grid, s.T_base_cam), ws.cell_size,
                          p.grid_size, PerceptionConfig().height, PerceptionConfig().plane)
    assert not hm.grid_view(hm.observed)[48:58, 5].any() and hm.grid_view(hm.observed)[48:58, 4].all()
    result = Perceiver(p, ws).perceive(s.frame, s.T_base_cam)
    assert result.poses == tuple(s.truth()) and result.layout is not None
    assert result.objects[0].confidence >= PerceptionConfig().low_confidence


def test_rotated_objects_get_their_cell_and_rotation_bin(rotated):
    """The 3x3 square at bin 4 and the 2x2 at bin 20 (30 degrees off axis) once read as bin 0 (their
    corners poke 2.5 mm out and edge dropout leaves almost no pixel there); the sub-cell fit, which
    turns the body continuously against every pixel of its outline, gets them."""
    s = rotated
    result = Perceiver(s.problem, s.cell.workspace).perceive(s.frame, s.T_base_cam)
    score = score_layout(s.problem, result.poses, s.truth())
    assert score.exact == score.objects, result.summary()
    assert result.layout is not None


@pytest.mark.parametrize("colours", ["different", "same", "depth only"])
def test_touching_objects_are_split(colours):
    """Two objects sharing a side: of different colours they are two segments; of one colour, or in a
    frame without colour, one segment (reported merged) that the joint fit still splits."""
    shapes = [rect(4, 3), rect(2, 5), rect(6, 2)]
    initial = [(20, 20, 0), (20, 24, 0), (45, 40, 0)]  # the first two share a side
    same = ((190, 0, 50), (190, 0, 50), (0, 103, 165)) if colours == "same" else ()
    p = Problem(shapes=shapes, initial=initial, target=[(5, 5, 0), (5, 20, 0), (5, 40, 0)], colors=same)
    s = Scene(p, seed=2)
    frame = replace(s.frame, color=None, color_timestamp=None) if colours == "depth only" else s.frame
    result = Perceiver(p, s.cell.workspace).perceive(frame, s.T_base_cam)
    merged = result.of_kind(DiagnosticKind.MERGED)
    if colours == "different":
        assert not merged, result.summary()
    else:
        assert merged and set(merged[0].objects) == {"object 0", "object 1"}
    assert score_layout(p, result.poses, s.truth()).exact == 3
    assert result.ok, result.summary()


def test_object_pushed_off_the_workspace_is_missing():
    shapes = [rect(4, 3), rect(2, 5), rect(3, 3)]
    p = Problem(shapes=shapes, initial=[(20, 20, 0), (40, 24, 0), (45, 50, 0)], target=[(5, 5, 0), (5, 20, 0), (5, 40, 0)])
    s = Scene(p, seed=3)
    adr = s.cell.index.object_qpos_adr[1]
    s.cell.data.qpos[adr:adr + 3] = (1.5, 1.5, 0.02)  # far off the table
    frame = s.read()
    result = Perceiver(p, s.cell.workspace).perceive(frame, s.T_base_cam)
    missing = result.of_kind(DiagnosticKind.MISSING)
    assert [d.objects for d in missing] == [("object 1",)]
    assert result.layout is None and not result.ok
    assert result.objects[1].pose is None and result.objects[0].pose == (20, 20, 0)


def test_occluded_object_is_missing_not_guessed(generated):
    s = generated[1]
    truth = s.truth()
    ws = s.cell.workspace
    # blind the camera over object 0 (as when something absorbs the projector's pattern)
    from npmo.calibration.workspace import object_pose_in_base

    centre = object_pose_in_base(ws, s.problem.shapes[0], truth[0], s.cell.config.object_height)[:3, 3]  # its top
    t_cam_base = np.linalg.inv(s.T_base_cam)
    pc = t_cam_base[:3, :3] @ centre + t_cam_base[:3, 3]
    k = s.frame.intrinsics
    u, v = k.fx * pc[0] / pc[2] + k.cx, k.fy * pc[1] / pc[2] + k.cy
    half = 0.5 * (max(max(a for a, _ in s.problem.shapes[0]), max(b for _, b in s.problem.shapes[0])) + 3) * ws.cell_size / pc[2] * k.fx
    depth = s.frame.depth.copy()
    depth[int(v - half):int(v + half) + 1, int(u - half):int(u + half) + 1] = 0.0
    result = Perceiver(s.problem, ws).perceive(DepthFrame(depth, k, 0.0), s.T_base_cam)
    missing = result.of_kind(DiagnosticKind.MISSING)
    assert any("object 0" in d.objects and "occluded" in d.message for d in missing), result.summary()
    assert result.objects[0].pose is None and result.layout is None


def test_foreign_object_is_an_unexpected_blob():
    shapes = [rect(4, 3), rect(2, 5), rect(5, 5)]
    scene_problem = Problem(shapes=shapes, initial=[(20, 20, 0), (40, 24, 0), (30, 50, 0)],
                            target=[(5, 5, 0), (5, 20, 0), (5, 40, 0)])
    s = Scene(scene_problem, seed=4)
    told = Problem(shapes=shapes[:2], initial=[(20, 20, 0), (40, 24, 0)], target=[(5, 5, 0), (5, 20, 0)])
    result = Perceiver(told, s.cell.workspace).perceive(s.frame, s.T_base_cam)
    blobs = result.of_kind(DiagnosticKind.UNEXPECTED_BLOB)
    assert len(blobs) == 1 and blobs[0].blocking
    cells = set(blobs[0].cells)
    assert len(cells & {(28 + a, 48 + b) for a in range(5) for b in range(5)}) >= 20
    assert result.poses == ((20, 20, 0), (40, 24, 0)) and not result.ok


def test_identical_shapes_are_reported_interchangeable():
    shapes = [rect(4, 3), rect(4, 3), rect(2, 2)]
    p = Problem(shapes=shapes, initial=[(20, 20, 0), (40, 44, 0), (50, 10, 0)], target=[(5, 5, 0), (5, 20, 0), (5, 40, 0)])
    s = Scene(p, seed=6)
    s.frame = replace(s.frame, color=None, color_timestamp=None)  # depth alone: identical shapes look alike
    result = Perceiver(p, s.cell.workspace).perceive(s.frame, s.T_base_cam)
    amb = result.of_kind(DiagnosticKind.AMBIGUOUS_IDENTITY)
    assert amb and set(amb[0].objects) == {"object 0", "object 1"} and not amb[0].blocking
    assert result.objects[0].interchangeable_with == ("object 1",)
    assert {result.poses[0], result.poses[1]} == {(20, 20, 0), (40, 44, 0)}
    # a prior breaks the tie
    swapped = Perceiver(p, s.cell.workspace).perceive(s.frame, s.T_base_cam, prior=[(40, 44, 0), (20, 20, 0), (50, 10, 0)])
    assert swapped.poses[:2] == ((40, 44, 0), (20, 20, 0))


def test_colour_tells_objects_of_identical_shape_apart():
    """Identical shapes of different colours: the colour says which is which, whatever the prior."""
    shapes = [rect(4, 3), rect(4, 3), rect(2, 2)]
    p = Problem(shapes=shapes, initial=[(20, 20, 0), (40, 44, 0), (50, 10, 0)], target=[(5, 5, 0), (5, 20, 0), (5, 40, 0)])
    s = Scene(p, seed=6)
    assert s.frame.color is not None and p.colors[0] != p.colors[1]
    perceiver = Perceiver(p, s.cell.workspace)
    for prior in (None, [(40, 44, 0), (20, 20, 0), (50, 10, 0)]):
        result = perceiver.perceive(s.frame, s.T_base_cam, prior=prior)
        assert result.poses[:2] == ((20, 20, 0), (40, 44, 0)), result.summary()
        assert not result.of_kind(DiagnosticKind.AMBIGUOUS_IDENTITY) and result.objects[0].interchangeable_with == ()


def test_perception_fails_loudly_on_a_mismatched_workspace(generated):
    from npmo.calibration.workspace import Workspace

    with pytest.raises(ValueError, match="does not match"):
        Perceiver(generated[0].problem, Workspace(grid_size=32))


def test_layout_check_matches_the_problems_own_validation():
    """Perception builds its layout without ``Problem.with_initial``'s per-cell checks: same layout, same errors."""
    from npmo.policies.problem import ProblemError

    p = Problem((rect(2, 1), rect(2, 2), L_SHAPE), ((1, 1, 0), (5, 5, 0), (10, 10, 3)), ((1, 1, 0), (5, 5, 0), (10, 10, 3)),
                walls=((20, 20), (20, 21)), grid_size=32, cell_size=0.0045)
    perceiver = Perceiver(p)
    errors = 0
    for poses in ([(2, 3, 0), (8, 8, 5), (14, 2, 0)],  # valid
                  [(2, 3, 0), (2, 3, 0), (14, 2, 0)],  # overlap
                  [(2, 3, 0), (21, 21, 0), (14, 2, 0)],  # wall
                  [(2, 3, 0), (32, 8, 0), (14, 2, 0)],  # outside
                  [(2, 3, 0), (8, 8, 0), (8, 9, 6)]):  # overlap after a rotation
        try:
            want = p.with_initial(poses)
        except ProblemError as exc:
            errors += 1
            with pytest.raises(ProblemError) as got:
                checked_layout(perceiver.scene, poses)
            assert str(got.value) == str(exc)
        else:
            assert checked_layout(perceiver.scene, poses) == want
    assert errors == 4


@pytest.fixture(scope="module")
def small_scene():
    p = Problem(shapes=[rect(4, 3), rect(1, 8)], initial=[(20, 20, 0), (40, 30, 0)], target=[(5, 5, 0), (5, 20, 0)])
    return Scene(p, seed=3)


@pytest.mark.parametrize("damage, says", [
    (lambda f: replace(f, color=f.color[::2, ::2]), "colour frame is 240x320, the depth 480x640"),
    (lambda f: replace(f, color_timestamp=f.timestamp + 0.5), "colour frame taken 500 ms from the depth"),
    (lambda f: replace(f, color_timestamp=None), "colour frame has no timestamp"),
    (lambda f: replace(f, color=np.full_like(f.color, 255)), "colour frame saturated"),
    (lambda f: replace(f, depth=np.where(np.arange(f.depth.shape[1]) < 50, np.nan, f.depth).astype(np.float32)),
     "NaN or infinite pixels"),
    (lambda f: replace(f, depth=np.zeros_like(f.depth)), "valid depth on 0 % of the pixels"),
])
def test_a_bad_frame_is_said_in_one_line_and_places_nothing(small_scene, damage, says):
    s = small_scene
    result = Perceiver(s.problem, s.cell.workspace).perceive(damage(s.frame), s.T_base_cam)
    bad = result.of_kind(DiagnosticKind.BAD_FRAME)
    assert len(bad) == 1 and bad[0].blocking and says in bad[0].message and "\n" not in bad[0].message, result.summary()
    assert not result.ok and all(o.pose is None and o.continuous is None for o in result.objects)


def test_a_frame_without_colour_is_perceived_on_depth_alone(small_scene):
    s = small_scene
    result = Perceiver(s.problem, s.cell.workspace).perceive(replace(s.frame, color=None, color_timestamp=None),
                                                             s.T_base_cam)
    assert result.ok and result.poses == tuple(s.truth()), result.summary()


def test_a_view_from_above_is_fused_with_home(small_scene):
    """The same look from home twice fuses into one result (two views) with the same poses, and a
    second view with a bad frame is named as such."""
    s = small_scene
    perceiver = Perceiver(s.problem, s.cell.workspace)
    fused = perceiver.perceive(s.frame, s.T_base_cam, extra_views=[(s.frame, s.T_base_cam)])
    assert fused.views == 2 and fused.ok and fused.poses == tuple(s.truth()), fused.summary()
    broken = replace(s.frame, color=s.frame.color[:10])
    bad = perceiver.perceive(s.frame, s.T_base_cam, extra_views=[(broken, s.T_base_cam)]).of_kind(DiagnosticKind.BAD_FRAME)
    assert bad and bad[0].message.startswith("view 2: colour frame is 10x640")


def test_an_expected_object_hidden_behind_a_wall_is_kept_and_one_that_left_is_not():
    """A 1-cell bar right behind a 5 cm wall (from home the wall hides its top): without a prior it is
    missing; expected there, nothing contradicts it and it is kept, with a confidence and a diagnostic
    that say so; expected where the camera sees bare table, it is not kept."""
    p = Problem(shapes=[rect(10, 1), rect(3, 3)], initial=[(52, 6, 0), (20, 30, 0)], target=[(5, 20, 0), (5, 35, 0)],
                walls=[(47, j) for j in range(7, 16)] + [(i, 7) for i in range(48, 58)])
    s = Scene(p, seed=7)
    perceiver = Perceiver(p, s.cell.workspace)
    assert perceiver.perceive(s.frame, s.T_base_cam).objects[0].pose is None
    kept = perceiver.perceive(s.frame, s.T_base_cam, prior=list(s.truth()))
    assert kept.ok and kept.poses == tuple(s.truth()), kept.summary()
    assert kept.objects[0].confidence < kept.objects[1].confidence
    assert any("kept where expected" in d.message and not d.blocking for d in kept.of_kind(DiagnosticKind.LOW_CONFIDENCE))
    left = perceiver.perceive(s.frame, s.T_base_cam, prior=[(52, 20, 0), (20, 30, 0)])
    assert left.objects[0].pose is None and left.of_kind(DiagnosticKind.MISSING)


def test_a_missing_object_makes_perception_ask_for_a_view_above_where_a_wall_hides_it():
    p = Problem(shapes=[rect(10, 1), rect(3, 3)], initial=[(52, 6, 0), (20, 30, 0)], target=[(5, 20, 0), (5, 35, 0)],
                walls=[(47, j) for j in range(7, 16)] + [(i, 7) for i in range(48, 58)])
    s = Scene(p, seed=7)
    result = Perceiver(p, s.cell.workspace).perceive(s.frame, s.T_base_cam)
    assert result.objects[0].pose is None and result.look_at
    truth = s.cell.ground_truth().objects[0].continuous
    assert min(np.hypot(x - truth.x_m, y - truth.y_m) for x, y in result.look_at) < 0.03


def test_touching_bodies_turned_either_side_of_a_bin_boundary_round_apart():
    """Two 6x1 bars touching side by side, turned 6 and 8 degrees: rounded one by one (bins 0 and 1)
    their footprints share cells; the nearest grid poses that do not overlap are taken instead."""
    from npmo.calibration.continuous_pose import ContinuousPose, of_grid_pose, rounded
    from npmo.perception.rounding import overlapping, without_overlaps
    from npmo.perception.scene_model import SceneModel

    bar = rect(6, 1)
    p = Problem(shapes=[bar, bar], initial=[(20, 20, 0), (20, 22, 0)], target=[(5, 5, 0), (5, 10, 0)])
    scene = SceneModel.build(p, PerceptionConfig())
    c = p.cell_size
    centre = of_grid_pose(bar, (20, 20, 0), c)
    a, b = ContinuousPose(centre.x_m, centre.y_m, 6.0), ContinuousPose(centre.x_m, centre.y_m + c, 8.0)
    naive = [rounded(bar, a, c), rounded(bar, b, c)]
    assert overlapping(scene, naive).all()
    apart = without_overlaps(scene, naive, [a, b], c)
    assert not overlapping(scene, apart).any() and apart != naive
    assert without_overlaps(scene, [(20, 20, 0), (30, 30, 0)], [a, b], c) == [(20, 20, 0), (30, 30, 0)]


def _laminate_look(shapes, poses_mm_deg, prior, seed: int = 3, expect: bool = True):
    """Perceive 5 mm tiles on the laminate table placed at continuous poses (mm, mm, deg; grid frame),
    RGB-D from home, with ``prior`` (grid poses; the scenario's initial layout) as the expected layout
    (``expect``; else none, a session's first look); returns (result, truth)."""
    from npmo.calibration.continuous_pose import ContinuousPose

    config = SceneConfig.laminate_tiles()
    n = len(shapes)
    p = Problem(shapes=shapes, initial=list(prior), target=[(32, 12 + 24 * k, 0) for k in range(n)])
    cell = SimWorkcell.build(p, config=config)
    cell.place_objects([ContinuousPose(x * 1e-3, y * 1e-3, yaw) for x, y, yaw in poses_mm_deg])
    with SimDepthCamera(cell, noise=DepthNoise(), seed=seed, color=True) as cam:
        frame = cam.read()
    t_base_cam = CameraPoseFromArm(cell.config.T_tool0_camera)(cell.index.arm_q(cell.data))
    perceiver = Perceiver(p, cell.workspace, PerceptionConfig.for_object_height(config.object_height, config.wall_height))
    return perceiver.perceive(frame, t_base_cam, list(prior) if expect else None), cell.ground_truth()


def _centre_mm(shape, pose, dx_mm: float = 0.0, dy_mm: float = 0.0, yaw: float = 0.0):
    """The body centre of ``shape`` at grid pose ``pose`` (rotation 0), moved and turned (mm, mm, deg)."""
    from npmo.calibration.continuous_pose import of_grid_pose

    c = of_grid_pose(shape, pose, 0.0045)
    return c.x_m * 1e3 + dx_mm, c.y_m * 1e3 + dy_mm, yaw % 360


def _assert_found_near_truth(result, truth, obj: int, mm: float = 1.0, deg: float = 2.0) -> None:
    got, true = result.objects[obj].continuous, truth.objects[obj].continuous
    assert result.objects[obj].pose is not None and got is not None, [d.message for d in result.diagnostics]
    assert math.hypot(got.x_m - true.x_m, got.y_m - true.y_m) < mm * 1e-3
    assert abs((got.yaw_deg - true.yaw_deg + 180) % 360 - 180) < deg
    assert not result.of_kind(DiagnosticKind.MISSING) and not result.of_kind(DiagnosticKind.UNEXPECTED_BLOB)


def test_a_thin_bar_knocked_to_56_degrees_is_found_where_it_went():
    """A 1 x 9 bar knocked out of its expected pose and turned 56 deg covers cells that touch only at
    their corners: what no fit explains is one 8-connected region, not two blobs of 3 cells, and the
    prior's rotation tie-break does not count against the region's evidence."""
    shapes = [rect(1, 9), rect(4, 4)]
    prior = [(47, 26, 0), (20, 40, 0)]
    result, truth = _laminate_look(shapes, [(239.6, 109.9, 55.9), (99.0, 189.0, 0.0)], prior)
    _assert_found_near_truth(result, truth, 0)


def test_a_long_bar_a_fraction_of_a_cell_off_its_row_is_one_segment_of_its_area():
    """A 23 x 1 bar 0.4 cell off its row covers two rows of cells, one of them less than half: those
    partly covered cells are its segment's edge, so the segment has the bar's area (a first look: no
    expected layout to fall back on)."""
    shapes = [rect(23, 1), rect(3, 3)]
    prior = [(30, 44, 0), (10, 10, 0)]
    result, truth = _laminate_look(shapes, [_centre_mm(shapes[0], prior[0], 0.0, -0.4 * 4.5),
                                            _centre_mm(shapes[1], prior[1])], prior, expect=False)
    _assert_found_near_truth(result, truth, 0)


def test_a_long_bar_turned_half_a_rotation_bin_is_found_in_its_own_colour():
    """A 15 x 1 bar turned 7 deg (half way between bins): the bin's template is off a cell at its
    ends, but a region of the bar's colour and area is the bar, and the sub-cell fit finds its turn (a
    first look: no expected layout to fall back on)."""
    shapes = [rect(15, 1), rect(2, 2)]
    prior = [(20, 33, 0), (40, 40, 0)]
    result, truth = _laminate_look(shapes, [_centre_mm(shapes[0], prior[0], 0.0, 0.0, -7.0),
                                            _centre_mm(shapes[1], prior[1])], prior, expect=False)
    _assert_found_near_truth(result, truth, 0)
    # confident as its sub-cell fit explains what was seen, not as the bin's template (0.02: the
    # runtime took it for a failed look)
    from npmo.runtime.config import PerceptionSettings

    assert result.objects[0].confidence > 4 * PerceptionSettings().min_confidence, result.objects[0]


def _look_at_a_rolled_bar(roll_deg: float, width: int, seed: int = 3):
    """A ``width`` x 13 two-colour tile on the laminate table, rolled ``roll_deg`` about its long axis
    (0: flat, 90: on its side, 180: turned over) where it was expected flat, and a 4 x 4 tile beside
    it, perceived from home; returns the result."""
    import mujoco

    from npmo.calibration.continuous_pose import of_grid_pose

    config = SceneConfig.laminate_tiles()
    shapes, prior = [rect(width, 13), rect(4, 4)], [(30, 26, 0), (10, 40, 0)]
    p = Problem(shapes=shapes, initial=list(prior), target=[(32, 12, 0), (32, 36, 0)])
    cell = SimWorkcell.build(p, config=config)
    cell.place_objects([of_grid_pose(s, q, 0.0045) for s, q in zip(shapes, prior)])
    m, d = cell.model, cell.data
    adr = cell.index.object_qpos_adr[0]
    roll = np.zeros(4)
    mujoco.mju_axisAngle2Quat(roll, np.array([0.0, 1.0, 0.0]), math.radians(roll_deg))  # the body's long axis
    turned = np.zeros(4)
    mujoco.mju_mulQuat(turned, d.qpos[adr + 3: adr + 7].copy(), roll)
    d.qpos[adr + 3: adr + 7] = turned
    if abs(roll_deg - 90) < 1:  # on its side, its centre at half its width
        d.qpos[adr + 2] += (width * 0.0045 - config.object_height) / 2
    mujoco.mj_forward(m, d)
    cell.settle(0.3)
    with SimDepthCamera(cell, noise=DepthNoise(), seed=seed, color=True) as cam:
        frame = cam.read()
    t_base_cam = CameraPoseFromArm(cell.config.T_tool0_camera)(cell.index.arm_q(cell.data))
    perceiver = Perceiver(p, cell.workspace, PerceptionConfig.for_object_height(config.object_height, config.wall_height))
    return perceiver.perceive(frame, t_base_cam, list(prior))


@pytest.mark.parametrize("roll_deg, width", [(180, 2), (180, 1), (90, 1)])
def test_a_two_colour_tile_turned_over_or_on_its_side_is_reported_not_flat(roll_deg, width):
    """Turned over, a tile's top is exactly as high and as wide as before: only its white core on top
    tells (a one-cell bar on its side, 5 mm wide and 4.5 mm high, shows its cap along one edge)."""
    result = _look_at_a_rolled_bar(roll_deg, width)
    not_flat = result.of_kind(DiagnosticKind.NOT_FLAT)
    assert [d.objects for d in not_flat] == [("object 0",)] and not_flat[0].blocking, result.diagnostics
    assert not result.ok


@pytest.mark.parametrize("width", [1, 2])
def test_a_flat_two_colour_tile_is_not_reported(width):
    result = _look_at_a_rolled_bar(0.0, width)
    assert result.ok and not result.of_kind(DiagnosticKind.NOT_FLAT), result.diagnostics
