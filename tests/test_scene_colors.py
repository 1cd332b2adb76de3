"""The scene's colours: each object in its problem colour, walls and table in theirs, matte, and a
rendered colour frame in which the tops read as those colours."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.policies.colors import DEFAULT_PALETTE, NAMED_COLORS, TABLE_RGB, WALL_RGB  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.sim_backend.rgb_noise import RGBNoise  # noqa: E402
from npmo.sim_backend.scene import SceneConfig, build_scene  # noqa: E402
from npmo.sim_backend.sim_camera import SimRGBCamera  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402

SQUARE = [(a, b) for a in range(3) for b in range(3)]
BAR = [(0, b) for b in range(5)]
WALLS = [(62, j) for j in range(64)]


def _problem(n: int, colors=()) -> Problem:
    poses = [(8 + 13 * (k % 4), 8 + 13 * (k // 4), 0) for k in range(n)]
    shapes = [SQUARE if k % 2 == 0 else BAR for k in range(n)]
    return Problem(shapes=shapes, initial=poses, target=poses, walls=WALLS, colors=colors)


def _rgb(model: mujoco.MjModel, geom: int) -> tuple[int, int, int]:
    r, g, b, _ = model.geom_rgba[geom]
    return (int(round(r * 255)), int(round(g * 255)), int(round(b * 255)))


def test_objects_take_the_default_palette_in_order():
    model, index = build_scene(_problem(5))
    for i in range(5):
        for g in (*index.object_geom_ids[i], *index.object_collision_geom_ids[i]):
            assert _rgb(model, int(g)) == DEFAULT_PALETTE[i]


def test_objects_take_the_colours_the_problem_gives_walls_and_table_theirs():
    given = (NAMED_COLORS["blue"], None, (10, 20, 30))
    model, index = build_scene(_problem(3, colors=given))
    assert [_rgb(model, int(index.object_geom_ids[i][0])) for i in range(3)] == [
        NAMED_COLORS["blue"], DEFAULT_PALETTE[1], (10, 20, 30)]
    assert _rgb(model, index.table_geom_id) == TABLE_RGB
    assert {_rgb(model, int(g)) for g in index.wall_geom_ids} == {WALL_RGB}
    cfg = SceneConfig(table_rgb=(1, 2, 3), wall_rgb=(4, 5, 6))
    model, index = build_scene(_problem(1), config=cfg)
    assert _rgb(model, index.table_geom_id) == (1, 2, 3)
    assert {_rgb(model, int(g)) for g in index.wall_geom_ids} == {(4, 5, 6)}


def test_bad_table_colour_is_refused():
    with pytest.raises(ValueError, match="table_rgb"):
        SceneConfig(table_rgb=(300, 0, 0))


def test_objects_walls_and_table_are_matte():
    model, index = build_scene(_problem(2))
    geoms = [index.table_geom_id, *index.wall_geom_ids, *index.object_geom_ids[0], *index.object_geom_ids[1]]
    for g in geoms:
        mat = model.geom_matid[int(g)]
        assert mat >= 0, "a coloured geom without the matte material"
        assert model.mat_specular[mat] <= 0.2 and model.mat_reflectance[mat] == 0.0


def _angle_deg(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.acos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)))


def _top_mask(cell: SimWorkcell, heights_m: float) -> np.ndarray:
    """Pixels whose rendered surface lies at ``heights_m`` above the table (within 1 mm)."""
    k = cell.index.intrinsics
    r = mujoco.Renderer(cell.model, k.height, k.width)
    try:
        r.enable_depth_rendering()
        r.update_scene(cell.data, camera=cell.index.camera_id)
        z = r.render()
    finally:
        r.close()
    v, u = np.mgrid[0:k.height, 0:k.width]
    pts = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z, np.ones_like(z)], -1)
    height = (pts @ cell.index.T_base_camera(cell.data).T)[..., 2]
    return np.abs(height - heights_m) < 0.001


def _segmentation(cell: SimWorkcell) -> np.ndarray:
    k = cell.index.intrinsics
    r = mujoco.Renderer(cell.model, k.height, k.width)
    try:
        r.enable_segmentation_rendering()
        r.update_scene(cell.data, camera=cell.index.camera_id)
        return r.render()[:, :, 0]
    finally:
        r.close()


def _inner(mask: np.ndarray) -> np.ndarray:
    """The mask less its outline (edge pixels blend with what lies beside them)."""
    m = mask.copy()
    m[1:, :] &= mask[:-1, :]
    m[:-1, :] &= mask[1:, :]
    m[:, 1:] &= mask[:, :-1]
    m[:, :-1] &= mask[:, 1:]
    return m


def test_rendered_tops_read_as_their_colours():
    """Every palette colour's top within 4 degrees (RGB vector angle) of its nominal colour and
    brighter than half of it, and at least 8 degrees from the rendered table (measured: 0.4 to 2.8
    and 9.3 degrees, light blue the closest to the grey table)."""
    n = len(DEFAULT_PALETTE)
    cell = SimWorkcell.build(_problem(n))
    with SimRGBCamera(cell, RGBNoise(enabled=False)) as cam:
        image = cam.read().image
    seg = _segmentation(cell)
    top = _top_mask(cell, cell.config.object_height)
    table = (seg == cell.index.table_geom_id) & _top_mask(cell, 0.0)
    table_rgb = image[table].mean(axis=0)
    assert _angle_deg(table_rgb, TABLE_RGB) < 1.0
    for i in range(n):
        pixels = image[_inner(np.isin(seg, cell.index.object_geom_ids[i])) & top]
        assert len(pixels) > 10, f"object {i}: too few top pixels seen"
        seen = pixels.mean(axis=0)
        assert _angle_deg(seen, DEFAULT_PALETTE[i]) < 4.0, (i, seen)
        assert 0.5 < np.linalg.norm(seen) / np.linalg.norm(DEFAULT_PALETTE[i]) < 1.05, (i, seen)
        assert _angle_deg(seen, table_rgb) > 8.0, (i, seen)
