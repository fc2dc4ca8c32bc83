"""Joint adjustment over flat ground, on exact synthetic links (no images).

A camera row flies 0.5 m over the floor z = 0 looking down; ground points are projected into
it, so map links and mission matches are exact and the true poses are known.
"""

from __future__ import annotations

import numpy as np
import pytest

from logproc.geometry import Camera, Pose, exp_so3, rotation_error_deg, translation_error
from logproc.localization.plane.adjust import MapLinks, PairMatches, adjust_on_plane

CAMERA = Camera(320, 240, 250.0, 250.0, 159.5, 119.5)
NORMAL, ORIGIN = np.array([0.0, 0.0, 1.0]), np.zeros(3)
DOWN = np.diag([1.0, -1.0, -1.0])  # world_from_cam rotation of a camera looking down (-z)


def truth(k: int) -> Pose:
    """world_from_cam of frame k: 4 cm apart along x, a little yaw."""
    return Pose(exp_so3(np.array([0.0, 0.0, 0.02 * k])) @ DOWN, np.array([0.04 * k, 0.0, 0.5]))


def seen(pose: Pose, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    uv, z = CAMERA.project(pose.inverse(), points)
    ok = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < CAMERA.width) & (uv[:, 1] >= 0) & (uv[:, 1] < CAMERA.height)
    return uv, ok


@pytest.fixture(scope="module")
def ground() -> np.ndarray:
    rng = np.random.default_rng(3)
    return np.c_[rng.uniform(-0.4, 0.6, 3000), rng.uniform(-0.4, 0.4, 3000), np.zeros(3000)]


def links_of(k: int, ground: np.ndarray, count: int, rng: np.random.Generator | None = None, noise_px: float = 0.0) -> MapLinks:
    """Frame k's first ``count`` ground points in view, their pixels with Gaussian noise."""
    uv, ok = seen(truth(k), ground)
    pick = np.flatnonzero(ok)[:count]
    noise = rng.normal(0, noise_px, (len(pick), 2)) if rng is not None else 0.0
    return MapLinks(uv[pick] + noise, ground[pick])


def pairs_of(frames: list[int], ground: np.ndarray, rng: np.random.Generator, noise_px: float) -> list[PairMatches]:
    out = []
    for a in frames:
        for b in frames:
            if 0 < b - a <= 2:
                ua, oka = seen(truth(a), ground)
                ub, okb = seen(truth(b), ground)
                both = oka & okb
                out.append(PairMatches(
                    a, b, ua[both] + rng.normal(0, noise_px, (both.sum(), 2)), ub[both] + rng.normal(0, noise_px, (both.sum(), 2))
                ))
    return out


def perturbed(k: int, rng: np.random.Generator) -> Pose:
    wc = truth(k)
    return Pose(exp_so3(rng.normal(0, 0.02, 3)) @ wc.rotation, wc.translation + rng.normal(0, 0.015, 3)).inverse()


def test_mission_matches_carry_the_map_across_frames_without_links(ground: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    frames = list(range(7))
    links = {k: links_of(k, ground, 80) for k in (0, 1, 5, 6)}  # frames 2-4: no map links
    pairs = pairs_of(frames, ground, rng, 0.3)
    fits = adjust_on_plane(NORMAL, ORIGIN, {k: perturbed(k, rng) for k in frames}, {k: CAMERA for k in frames},
                           links, pairs)
    assert set(fits) == set(frames)
    for k in frames:
        found = fits[k].cam_from_world.inverse()
        assert translation_error(found, truth(k)) < 0.002, k
        assert rotation_error_deg(found, truth(k)) < 0.2, k
        assert fits[k].mission_inliers > 100, k
    assert fits[3].map_inliers == 0 and fits[0].map_inliers == 80


def test_wrong_map_links_of_one_frame_are_outvoted_by_its_neighbours(ground: np.ndarray) -> None:
    rng = np.random.default_rng(1)
    frames = list(range(5))
    links = {k: links_of(k, ground, 80) for k in frames}
    # frame 2's links: the right pixels tied to ground points one 3 cm "tile" off (aliasing)
    bad = links[2]
    shift = np.array([0.03, 0.0, 0.0])
    links[2] = MapLinks(bad.points_xy[:60], bad.points_xyz[:60] + shift)
    start = {k: perturbed(k, rng) for k in frames}
    start[2] = Pose(truth(2).rotation, truth(2).translation + shift).inverse()  # where the links put it
    fits = adjust_on_plane(NORMAL, ORIGIN, start, {k: CAMERA for k in frames}, links, pairs_of(frames, ground, rng, 0.3))
    assert translation_error(fits[2].cam_from_world.inverse(), truth(2)) < 0.003
    assert fits[2].map_inliers == 0 and fits[2].mission_inliers > 100


def test_no_map_links_means_no_gauge(ground: np.ndarray) -> None:
    rng = np.random.default_rng(2)
    frames = [0, 1, 2]
    assert adjust_on_plane(NORMAL, ORIGIN, {k: truth(k).inverse() for k in frames}, {k: CAMERA for k in frames},
                           {}, pairs_of(frames, ground, rng, 0.0)) == {}


def test_a_long_mission_is_solved_in_blocks_with_the_same_result(ground: np.ndarray) -> None:
    rng = np.random.default_rng(4)
    frames = list(range(12))
    wide = np.c_[rng.uniform(-0.4, 0.9, 4000), rng.uniform(-0.4, 0.4, 4000), np.zeros(4000)]
    links = {k: links_of(k, wide, 40) for k in frames if k % 4 == 0}
    pairs = pairs_of(frames, wide, rng, 0.3)
    start = {k: perturbed(k, rng) for k in frames}
    cams = {k: CAMERA for k in frames}
    whole = adjust_on_plane(NORMAL, ORIGIN, start, cams, links, pairs)
    blocks = adjust_on_plane(NORMAL, ORIGIN, start, cams, links, pairs, window=6, margin=2)
    assert set(blocks) == set(frames)
    for k in frames:
        assert translation_error(blocks[k].cam_from_world.inverse(), truth(k)) < 0.003, k
        assert translation_error(blocks[k].cam_from_world.inverse(), whole[k].cam_from_world.inverse()) < 0.002, k


def test_the_gyro_prior_pins_rotations_that_few_noisy_links_leave_loose(ground: np.ndarray) -> None:
    from logproc.localization.plane.adjust import RelativeRotation

    rng = np.random.default_rng(5)
    frames = list(range(6))
    links = {k: links_of(k, ground, 12, rng, noise_px=1.5) for k in frames}
    start = {k: perturbed(k, rng) for k in frames}
    cams = {k: CAMERA for k in frames}
    gyro = [RelativeRotation(a, a + 1, truth(a + 1).rotation.T @ truth(a).rotation) for a in frames[:-1]]

    def mean_rotation_error(**kw: object) -> float:
        fits = adjust_on_plane(NORMAL, ORIGIN, start, cams, links, [], **kw)  # type: ignore[arg-type]
        return float(np.mean([rotation_error_deg(fits[k].cam_from_world.inverse(), truth(k)) for k in frames]))

    alone = mean_rotation_error()
    with_gyro = mean_rotation_error(relative=gyro, rotation_px_per_rad=3000.0, gap=1)
    assert with_gyro < 0.6 * alone


def test_a_gyro_that_disagrees_throughout_is_not_used(ground: np.ndarray) -> None:
    from logproc.localization.plane.adjust import RelativeRotation

    rng = np.random.default_rng(6)
    frames = list(range(5))
    links = {k: links_of(k, ground, 30, rng, noise_px=1.0) for k in frames}
    start = {k: perturbed(k, rng) for k in frames}
    cams = {k: CAMERA for k in frames}
    still = [RelativeRotation(a, a + 1, np.eye(3)) for a in frames[:-1]]  # truth turns 1.15 deg a frame
    fits = adjust_on_plane(NORMAL, ORIGIN, start, cams, links, [], relative=still, rotation_px_per_rad=3000.0, gap=1)
    for k in frames:
        assert rotation_error_deg(fits[k].cam_from_world.inverse(), truth(k)) < 0.5, k


def test_normal_equations_summed_in_chunks_are_those_summed_at_once(ground: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> None:
    from logproc.localization.plane import adjust

    rng = np.random.default_rng(5)
    frames = list(range(6))
    links = {k: links_of(k, ground, 30, rng, 0.5) for k in frames if k % 2 == 0}
    pairs = pairs_of(frames, ground, rng, 0.3)
    start = {k: perturbed(k, rng) for k in frames}
    problem = adjust._Problem(NORMAL, ORIGIN, frames, start, {k: CAMERA for k in frames}, links, pairs, [], 0.0)
    x = rng.normal(0, 1e-3, (len(frames), 6))
    res = problem.residuals(x)
    jac = problem.jacobians(x, np.arange(len(frames)) % 3)
    weights = rng.uniform(0.2, 1.0, len(res))
    assert len(res) > 1000
    monkeypatch.setattr(adjust, "_ROWS_PER_SUM", 10**9)
    H_once, g_once = problem.normal_equations(res, jac, weights)
    monkeypatch.setattr(adjust, "_ROWS_PER_SUM", 97)  # many chunks, one row pair split across two
    H_chunks, g_chunks = problem.normal_equations(res, jac, weights)
    np.testing.assert_allclose(H_chunks, H_once, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(g_chunks, g_once, rtol=1e-10, atol=1e-9)
    assert np.abs(H_once).max() > 1.0  # something was summed
