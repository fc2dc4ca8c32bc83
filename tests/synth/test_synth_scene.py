"""The height field, the ray caster and the texture pyramid are exact / consistent."""

from __future__ import annotations

import numpy as np
import pytest

from logproc.errors import SynthError
from logproc.synth.scene import GridSpec, HeightField, Scene, TexturePyramid
from logproc.synth.terrain import TERRAINS, build_scene


def _bumpy(seed: int = 0) -> HeightField:
    grid = GridSpec.covering((-1.0, -1.0, 1.0, 1.0), 0.02)
    rng = np.random.default_rng(seed)
    x, y = grid.node_xy()
    h = 0.15 * np.sin(3 * x) * np.cos(2 * y) + 0.01 * rng.standard_normal(grid.shape)
    h += 0.3 * np.exp(-((x - 0.2) ** 2 + (y + 0.1) ** 2) / 0.02)  # a steep rock
    return HeightField(grid, h)


def _scene(hf: HeightField) -> Scene:
    tex = TexturePyramid(hf.grid, np.ones((*hf.grid.shape, 4), np.float32))
    normals = np.zeros((*hf.grid.shape, 3), np.float32)
    normals[..., 2] = 1
    return Scene("test", hf, tex, normals)


def test_height_at_interpolates_nodes_bilinearly() -> None:
    hf = _bumpy()
    x, y = hf.grid.node_xy()
    nodes = np.column_stack([np.broadcast_to(x, hf.grid.shape).ravel(), np.broadcast_to(y, hf.grid.shape).ravel()])
    np.testing.assert_allclose(hf.height_at(nodes), hf.heights.ravel(), atol=1e-12)
    # Midpoint of a cell is the mean of its four corners.
    c = hf.grid.cell
    mid = np.array([[hf.grid.origin_xy[0] + 10.5 * c, hf.grid.origin_xy[1] + 7.5 * c]])
    corners = hf.heights[7:9, 10:12].mean()
    assert hf.height_at(mid)[0] == pytest.approx(corners, abs=1e-12)


def test_gradient_matches_finite_differences() -> None:
    hf = _bumpy()
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.9, 0.9, (200, 2))
    _, grad = hf.height_and_gradient_at(xy)
    ex, ey = np.array([1e-7, 0.0]), np.array([0.0, 1e-7])
    gx = (hf.height_at(xy + ex) - hf.height_at(xy - ex)) / 2e-7
    gy = (hf.height_at(xy + ey) - hf.height_at(xy - ey)) / 2e-7
    np.testing.assert_allclose(grad[:, 0], gx, atol=1e-5)
    np.testing.assert_allclose(grad[:, 1], gy, atol=1e-5)


def test_rays_hit_the_first_crossing_exactly() -> None:
    hf = _bumpy()
    scene = _scene(hf)
    rng = np.random.default_rng(2)
    n = 300
    origins = np.column_stack([rng.uniform(-0.5, 0.5, (n, 2)), np.full(n, 1.5)])
    dirs = np.column_stack([rng.uniform(-0.6, 0.6, (n, 2)), -np.ones(n)])  # up to ~40 deg off nadir
    t, hit = scene.surface_point(origins, dirs)
    assert hit.all()
    pts = origins + t[:, None] * dirs
    np.testing.assert_allclose(pts[:, 2], hf.height_at(pts[:, :2]), atol=1e-9)
    # Brute force: dense sampling along each ray finds no earlier crossing.
    ts = np.linspace(0, 1, 4001)[None, :] * t[:, None]
    samples = origins[:, None, :] + ts[:, :, None] * dirs[:, None, :]
    clearance = samples[..., 2] - hf.height_at(samples[..., :2].reshape(-1, 2)).reshape(samples.shape[:2])
    assert (clearance[:, :-1] > -1e-9).all()


def test_rays_pointing_up_miss() -> None:
    scene = _scene(_bumpy())
    t, hit = scene.surface_point(np.array([0.0, 0.0, 1.0]), np.array([[0.1, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    assert not hit[0] and np.isinf(t[0])
    assert hit[1]


def test_slope_bound_covers_the_true_gradient() -> None:
    hf = _bumpy()
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.99, 0.99, (2000, 2))
    _, grad = hf.height_and_gradient_at(xy)
    u, v = hf.grid.to_grid(xy)
    bound = hf.slope_tiles[(v / hf.tile).astype(int), (u / hf.tile).astype(int)]
    assert (np.linalg.norm(grad, axis=1) <= bound + 1e-9).all()


def test_texture_pyramid_levels_average_and_filter() -> None:
    grid = GridSpec.covering((0.0, 0.0, 1.27, 1.27), 0.01)
    rng = np.random.default_rng(4)
    data = rng.uniform(0, 1, (*grid.shape, 2)).astype(np.float32)
    tex = TexturePyramid(grid, data)
    assert len(tex.levels) > 3
    xy = rng.uniform(0.1, 1.1, (500, 2))
    fine = tex.sample(xy, np.full(500, 0.005))
    coarse = tex.sample(xy, np.full(500, 0.16))
    # Level 0 keeps the noise; a 16-texel footprint averages it toward the mean (0.5).
    assert fine.std() > 0.15  # bilinear between uniform noise texels: ~0.2
    assert coarse.std() < 0.5 * fine.std()
    assert abs(coarse.mean() - 0.5) < 0.05


@pytest.mark.parametrize("env", sorted(TERRAINS))
def test_every_terrain_builds_with_finite_values(env: str) -> None:
    scene = build_scene(env, (-1.5, -1.0, 1.5, 1.0), (-0.5, -0.5, 0.5, 0.5), texel_m=0.01, seed=5)
    assert np.isfinite(scene.height.heights).all()
    alb = scene.texture.levels[0]
    assert np.isfinite(alb).all() and alb[..., :3].min() >= 0 and alb[..., :3].max() <= 1
    assert alb[..., :3].std() > 0.02  # textured
    assert scene.describe()["env"] == env


def test_unknown_environment_is_a_synth_error() -> None:
    with pytest.raises(SynthError, match="unknown environment"):
        build_scene("lava", (0, 0, 1, 1), (0, 0, 1, 1), texel_m=0.01, seed=0)
