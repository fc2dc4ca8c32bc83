"""The plane stage on rendered views of a textured floor (y = 0, y up).

The views are ray-cast here (pixel ray -> floor point -> texture), independently of the
homographies the stage uses, so a wrong homography cannot cancel itself out.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from logproc.geometry import Camera, Pose, exp_so3, log_so3, rotation_error_deg, translation_error
from logproc.localization.config import PlaneConfig
from logproc.localization.imu import ImuAtFrames, imu_at_frames
from logproc.localization.plane.ground import GroundPlane, fit_ground_plane
from logproc.localization.plane.localizer import PlaneLocalizer
from logproc.localization.plane.track import plane_localize
from logproc.localization.state import FrameState, QueryFrame
from logproc.records import ImuSample, LocalizationStatus

UP = np.array([0.0, 1.0, 0.0])
TEXTURE_RES = 0.001  # m per texture pixel, texture centred on the origin
CAMERA = Camera(320, 240, 250.0, 250.0, 159.5, 119.5)


@pytest.fixture(scope="module")
def texture() -> np.ndarray:
    """2.4 m x 2.4 m of multi-scale coloured noise with blobs (RGB, 1 mm per pixel)."""
    import cv2

    rng = np.random.default_rng(7)
    size = 2400
    tex = np.zeros((size, size, 3), np.float32)
    for sigma, weight in ((2, 0.35), (6, 0.35), (20, 0.3)):
        noise = rng.normal(size=(size // 2, size // 2, 3)).astype(np.float32)
        noise = cv2.GaussianBlur(noise, (0, 0), sigma / 2)
        noise = cv2.resize(noise, (size, size))
        tex += weight * noise / noise.std()
    for _ in range(600):
        c = rng.integers(0, size, 2)
        cv2.circle(tex, (int(c[0]), int(c[1])), int(rng.integers(4, 25)), rng.normal(size=3).tolist(), -1)
    return np.clip(128 + 40 * tex, 0, 255).astype(np.uint8)


def look(centre: np.ndarray, heading_deg: float, pitch_deg: float) -> Pose:
    """world_from_cam of a camera at ``centre`` heading ``heading_deg`` about y (0: +x),
    pitched down by ``pitch_deg`` (OpenCV axes: x right, y down, z forward)."""
    h = np.radians(heading_deg)
    forward = np.array([np.cos(h), 0.0, -np.sin(h)])
    p = np.radians(pitch_deg)
    z = np.cos(p) * forward - np.sin(p) * UP
    x = np.cross(z, UP)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Pose(np.stack([x, y, z], axis=1), centre)


def render(texture: np.ndarray, world_from_cam: Pose, camera: Camera = CAMERA) -> np.ndarray:
    """Ray-cast the floor: each pixel's ray meets y = 0 at a texture sample."""
    import cv2

    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1)
    rays = rays @ world_from_cam.rotation.T
    c = world_from_cam.translation
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -c[1] / rays[..., 1]
    hit = c + s[..., None] * rays
    half = texture.shape[0] / 2
    map_x = (hit[..., 0] / TEXTURE_RES + half).astype(np.float32)
    map_y = (hit[..., 2] / TEXTURE_RES + half).astype(np.float32)
    map_x[~(s > 0)] = -1
    return np.asarray(cv2.remap(texture, map_x, map_y, cv2.INTER_AREA, borderValue=(0, 0, 0)))


FLOOR = GroundPlane(
    origin_xyz=np.zeros(3),
    normal_xyz=UP.copy(),
    axes_xyz=np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),  # e1 x e2 = up
    inlier_fraction=1.0,
    camera_height=0.3,
)


@pytest.fixture(scope="module")
def survey(texture: np.ndarray) -> tuple[list[Pose], list[np.ndarray]]:
    """A map pass: 0.3 m up, pitched 35 deg, heading +x, 21 frames 6 cm apart."""
    poses = [look(np.array([x, 0.3, 0.0]), 0.0, 35.0) for x in np.arange(-0.7, 0.55, 0.06)]
    return poses, [render(texture, p) for p in poses]


@pytest.fixture(scope="module")
def localizer(survey: tuple[list[Pose], list[np.ndarray]]) -> PlaneLocalizer:
    from logproc.frontend.config import FeaturesConfig, MatchingConfig
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher

    poses, images = survey
    return PlaneLocalizer(
        FLOOR,
        [p.inverse() for p in poses],
        [CAMERA] * len(poses),
        lambda j: images[j],
        make_extractor(FeaturesConfig(extractor="xfeat", max_keypoints=512)),
        make_matcher(MatchingConfig(), "xfeat"),
        PlaneConfig(mode="on", min_inliers=30),
    )


def mission_pose(k: int) -> Pose:
    """The mission flies back over the survey: higher, steeper, the opposite heading."""
    return look(np.array([0.45 - 0.05 * k, 0.42, 0.03 - 0.005 * k]), 180.0 + 1.0 * k, 50.0)


def up_in_camera(world_from_cam: Pose) -> np.ndarray:
    return np.asarray(world_from_cam.rotation.T @ UP)


def test_fit_ground_plane_finds_the_floor_and_rejects_a_heap() -> None:
    rng = np.random.default_rng(0)
    tilt = exp_so3(np.array([0.05, 0.0, 0.02]))
    floor = np.c_[rng.uniform(-2, 2, 700), rng.normal(0, 0.002, 700), rng.uniform(-2, 2, 700)] @ tilt.T
    clutter = rng.uniform([-2, 0.05, -2], [2, 0.4, 2], (300, 3))
    centres = np.c_[rng.uniform(-1, 1, 30), np.full(30, 0.5), rng.uniform(-1, 1, 30)] @ tilt.T
    plane = fit_ground_plane(np.vstack([floor, clutter]), centres, tolerance=0.03, min_fraction=0.35)
    assert plane is not None
    assert np.degrees(np.arccos(plane.normal_xyz @ (tilt @ UP))) < 0.3
    assert 0.65 < plane.inlier_fraction < 0.75
    assert plane.camera_height == pytest.approx(0.5, abs=0.01)
    assert np.allclose(np.cross(plane.axes_xyz[0], plane.axes_xyz[1]), plane.normal_xyz)
    heap = rng.normal(size=(800, 3))
    assert fit_ground_plane(heap, centres * 5, tolerance=0.03, min_fraction=0.35) is None


def test_imu_at_frames_gives_up_and_the_gyro_rotation() -> None:
    rate = np.array([0.0, 0.3, 0.1])  # rad/s, constant
    world_from_body0 = look(np.zeros(3), 0.0, 40.0).rotation
    samples = []
    for k in range(201):  # 2 s at 100 Hz
        t = k * 0.01
        world_from_body = world_from_body0 @ exp_so3(rate * t)
        force = world_from_body.T @ (9.81 * UP)
        samples.append(ImuSample(k * 10_000_000, k * 10_000_000, "imu", rate.copy(), force))
    stamps = [500_000_000, 1_255_000_000, 3_000_000_000]  # the last one after the samples
    imu = imu_at_frames(stamps, iter(samples))
    a0, a1 = imu.attitude[0], imu.attitude[1]
    assert a0 is not None and a1 is not None and imu.attitude[2] is None
    expected = exp_so3(rate * 0.755)
    assert np.degrees(np.linalg.norm(log_so3(a0.T @ a1 @ expected.T))) < 0.05
    up0 = imu.up[0]
    assert up0 is not None
    true_up = (world_from_body0 @ exp_so3(rate * 0.5)).T @ UP
    assert np.degrees(np.arccos(np.clip(up0 @ true_up, -1, 1))) < 3.0  # the window averages a turn
    assert imu.up[2] is None


def test_localize_refines_a_rough_guess_of_a_reversed_higher_view(
    texture: np.ndarray, localizer: PlaneLocalizer
) -> None:
    truth = mission_pose(3)
    image = render(texture, truth)
    off = Pose(exp_so3(np.radians([2.0, -2.0, 1.5])), np.array([0.02, -0.01, 0.015]))
    guess = Pose(truth.rotation @ off.rotation, truth.translation + off.translation)
    est = localizer.localize(image, CAMERA, guess.inverse())
    assert est is not None and est.num_inliers >= 30
    found = est.cam_from_world.inverse()
    assert translation_error(found, truth) < 0.004
    assert rotation_error_deg(found, truth) < 0.5


class _CountingMatcher:
    """A matcher that counts the pairs it is asked to match."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.name, self.pairs = inner, inner.name, 0

    def match(self, a: Any, b: Any) -> Any:
        return self.match_many(a, [b])[0]

    def match_many(self, a: Any, others: Any) -> Any:
        self.pairs += len(others)
        return self.inner.match_many(a, others)


def _counting(localizer: PlaneLocalizer, **changes: Any) -> tuple[PlaneLocalizer, _CountingMatcher]:
    """``localizer`` with ``changes`` to its config and a matcher that counts its pairs."""
    counting = _CountingMatcher(localizer.matcher)
    loc = PlaneLocalizer(FLOOR, localizer.map_poses, localizer.map_cameras, localizer.map_images,
                         localizer.extractor, counting, replace(localizer.config, **changes))
    return loc, counting


def test_localize_stops_matching_map_frames_once_a_pose_is_confident(
    texture: np.ndarray, localizer: PlaneLocalizer
) -> None:
    truth = mission_pose(3)
    image = render(texture, truth)
    guess = Pose(truth.rotation @ exp_so3(np.radians([1.0, -1.0, 0.5])), truth.translation + 0.01)
    pairs = {}
    for batch, stop in ((0, 100), (1, 30), (2, 10_000)):
        loc, counting = _counting(localizer, match_batch=batch, early_stop_inliers=stop)
        est = loc.localize(image, CAMERA, guess.inverse(), passes=1)
        assert est is not None and translation_error(est.cam_from_world.inverse(), truth) < 0.006, batch
        pairs[batch] = counting.pairs
    assert pairs[0] == localizer.config.map_frames  # all at once
    assert pairs[1] == 1  # the first map frame gave a confident pose
    assert pairs[2] == localizer.config.map_frames  # never confident enough: every batch


def test_a_pose_with_enough_inliers_is_not_matched_again_from_itself(
    texture: np.ndarray, localizer: PlaneLocalizer
) -> None:
    truth = mission_pose(3)
    image = render(texture, truth)
    # 2 cm off: the first pose moves more than 2 % of the camera height from its guess
    guess = Pose(truth.rotation @ exp_so3(np.radians([2.0, -2.0, 1.5])), truth.translation + 0.02)
    pairs, inliers = {}, {}
    for again_below in (0, 30, 10_000):
        loc, counting = _counting(localizer, again_below_inliers=again_below)
        est = loc.localize(image, CAMERA, guess.inverse(), passes=2)
        assert est is not None and translation_error(est.cam_from_world.inverse(), truth) < 0.006, again_below
        pairs[again_below], inliers[again_below] = counting.pairs, est.num_inliers
    n = localizer.config.map_frames
    assert pairs[0] == 2 * n  # it moved: matched again from the new pose
    assert inliers[30] >= 30 and pairs[30] == n  # confident after the first view
    assert pairs[10_000] == 2 * n  # never confident enough to stop


def test_a_guess_no_map_frame_sees_fails_instead_of_raising(texture: np.ndarray, localizer: PlaneLocalizer) -> None:
    truth = mission_pose(3)
    far = Pose(truth.rotation, truth.translation + np.array([30.0, 0.0, 0.0]))  # beyond the survey
    assert localizer.localize(render(texture, truth), CAMERA, far.inverse()) is None


def test_ratio_matches_are_opencvs_brute_force_knn_with_the_ratio_test() -> None:
    import cv2

    from logproc.localization.plane.localizer import _ratio_matches

    rng = np.random.default_rng(3)
    a = rng.uniform(0, 100, (300, 128)).astype(np.float32)
    b = np.vstack([a[:200] + rng.normal(0, 4, (200, 128)), rng.uniform(0, 100, (150, 128))]).astype(np.float32)
    b = b[rng.permutation(len(b))]
    iq, it = _ratio_matches(a, b, 0.8)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(a, b, k=2)
    expected = {(m[0].queryIdx, m[0].trainIdx) for m in knn if m[0].distance < 0.8 * m[1].distance}
    assert len(expected) >= 150
    assert set(zip(iq.tolist(), it.tolist(), strict=True)) == expected


def test_search_finds_the_pose_from_gravity_alone(texture: np.ndarray, localizer: PlaneLocalizer) -> None:
    truth = mission_pose(2)
    image = render(texture, truth)
    guesses = localizer.search(image, CAMERA, up_in_camera(truth))
    assert guesses, "no similarity hypothesis"
    best = min(guesses, key=lambda g: translation_error(g.inverse(), truth))
    assert translation_error(best.inverse(), truth) < 0.05  # a coarse guess: height from the scale
    est = localizer.localize(image, CAMERA, best, passes=3)
    assert est is not None
    assert translation_error(est.cam_from_world.inverse(), truth) < 0.004


def test_search_without_the_floor_in_view_gives_nothing(localizer: PlaneLocalizer) -> None:
    level = look(np.array([0.0, 0.3, 0.0]), 0.0, -10.0)  # looking slightly up
    image = np.zeros((CAMERA.height, CAMERA.width, 3), np.uint8)
    assert localizer.search(image, CAMERA, up_in_camera(level)) == []


def test_plane_localize_tracks_a_mission_and_reports_a_blank_frame_failed(
    texture: np.ndarray, localizer: PlaneLocalizer
) -> None:
    truths = [mission_pose(k) for k in range(6)]
    images = [render(texture, t) for t in truths]
    images[4] = np.zeros_like(images[4])
    frames = [QueryFrame(k, str(k), k * 200_000_000, k * 200_000_000, "camera", CAMERA) for k in range(6)]
    states = [FrameState() for _ in frames]
    imu = ImuAtFrames([up_in_camera(t) for t in truths], [t.rotation for t in truths], [(0, 8_000_000_000)] * len(truths))
    counts = plane_localize(frames, states, lambda i: images[i], imu, localizer)
    assert counts["search_hits"] >= 1
    assert not states[4].localized  # blank: failed, not given a neighbour's pose
    for k in (0, 1, 2, 3, 5):
        st = states[k]
        assert st.localized and st.stage == "plane", k
        assert st.status in (LocalizationStatus.ANCHOR, LocalizationStatus.TEMPORAL)
        assert st.cam_from_world is not None
        assert translation_error(st.cam_from_world.inverse(), truths[k]) < 0.01, k


def test_tracking_without_gravity_needs_an_anchor(texture: np.ndarray, localizer: PlaneLocalizer) -> None:
    truths = [mission_pose(k) for k in range(3)]
    images = [render(texture, t) for t in truths]
    frames = [QueryFrame(k, str(k), k * 200_000_000, k * 200_000_000, "camera", CAMERA) for k in range(3)]
    no_gravity = replace(localizer.config, gravity="none")
    loc = PlaneLocalizer(
        FLOOR, localizer.map_poses, localizer.map_cameras, localizer.map_images,
        localizer.extractor, localizer.matcher, no_gravity,
    )
    states = [FrameState() for _ in frames]
    plane_localize(frames, states, lambda i: images[i], ImuAtFrames.none(3), loc)
    assert not any(s.localized for s in states)  # nothing to start from
    states[0] = FrameState(status=LocalizationStatus.ANCHOR, stage="global", cam_from_world=truths[0].inverse())
    plane_localize(frames, states, lambda i: images[i], ImuAtFrames.none(3), loc)
    assert all(s.localized for s in states)
    assert translation_error(states[2].cam_from_world.inverse(), truths[2]) < 0.005  # type: ignore[union-attr]


def _floor_recordings(texture: np.ndarray, survey: tuple[list[Pose], list[np.ndarray]], work: Path, extra: str = "") -> tuple[list[Pose], Path]:
    """A floor survey's map recording and a 6-frame mission over it (with an IMU) written
    with our writer into ``work``, and a recipe (plus ``extra`` TOML) that leaves every frame
    to the plane stage; the mission's true poses and the recipe's path."""
    from logproc.io import RecordingWriter
    from logproc.records import PoseSample

    poses, images = survey
    with RecordingWriter(work / "map.mcap", "mcap-ros2") as out:
        for k, (pose, image) in enumerate(zip(poses, images, strict=True)):
            t = 1_000_000_000 + k * 200_000_000
            out.write_camera_info("/camera/camera_info", t, t, CAMERA, "camera")
            out.write_image("/camera/image/compressed", t, t, image, "camera", jpeg_quality=95)
            out.write_pose("/gt/camera_pose", PoseSample(t, t, "map", "camera", pose))
    truths = [mission_pose(k) for k in range(6)]
    t0 = 9_000_000_000
    with RecordingWriter(work / "mission.mcap", "mcap-ros2") as out:
        for k in range(-10, 6 * 20 + 10):  # 100 Hz; the camera holds still between frames here
            t = t0 + k * 10_000_000
            truth = truths[min(max(k // 20, 0), 5)]
            out.write_imu("/imu/data", ImuSample(t, t, "camera", np.zeros(3), 9.81 * up_in_camera(truth)))
        for k, truth in enumerate(truths):
            t = t0 + k * 200_000_000
            out.write_camera_info("/camera/camera_info", t, t, CAMERA, "camera")
            out.write_image("/camera/image/compressed", t, t, render(texture, truth), "camera", jpeg_quality=95)
    recipe = work / "floor.toml"
    recipe.write_text(
        'extends = "default"\nname = "floor"\n'
        "[features]\nmax_keypoints = 512\nresize_max = 320\n"
        "[map]\nneighbours = 4\ncovisible_pairs = 0\nkeep_images = true\n"
        "[retrieval]\nnum_clusters = 8\ntop_k = 3\n"
        "[global_match]\nmin_inliers = 200\n"  # out of reach here: the plane stage must do it
        "[plane]\nmode = \"on\"\nmin_inliers = 30\n" + extra
    )
    return truths, recipe


def _stages_report(path: Path) -> dict[str, Any]:
    import json

    from logproc.io.mcap_source import McapSource

    source = McapSource(path)
    try:
        meta = source.metadata()
    finally:
        source.close()
    return {k: json.loads(v) for k, v in meta["logproc.stages"].items()}


def test_cli_map_and_localize_a_floor_survey_with_the_plane_stage(
    texture: np.ndarray, survey: tuple[list[Pose], list[np.ndarray]], tmp_path: Path
) -> None:
    """Recordings written with our writer; `logproc map` + `logproc localize` with a recipe
    that turns the plane stage on; the output says which frames the stage localized."""
    from logproc.cli import main
    from logproc.io import read_results

    work = tmp_path
    truths, recipe = _floor_recordings(texture, survey, work)
    common = ["--quiet", "--recipe", str(recipe)]
    assert main(["map", str(work / "map.mcap"), "-o", str(work / "map"), *common]) == 0
    assert (work / "map" / "images").is_dir()
    out_path = work / "out.mcap"
    assert main(["localize", "--map", str(work / "map"), str(work / "mission.mcap"), "-o", str(out_path), *common]) == 0
    results = read_results(out_path)
    assert len(results) == 6
    by_plane = [r for r in results if r.stage == "plane"]
    assert len(by_plane) >= 5
    for r in results:
        if r.world_from_cam is None:
            continue
        k = results.index(r)
        assert translation_error(r.world_from_cam, truths[k]) < 0.01, k
    stages = _stages_report(out_path)
    report = stages["plane"]
    assert report["ran"] is True and report["search_hits"] >= 1
    assert report["plane"]["normal_xyz"][1] > 0.99
    assert "plane_retry" not in stages  # nothing was dropped at the end


def test_frames_the_final_checks_drop_get_the_plane_stage_again(
    texture: np.ndarray, survey: tuple[list[Pose], list[np.ndarray]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Poses the checks at the end drop were made before the plane stage ran, so it never
    tried those frames: with ``retry_dropped`` it runs again on them, and the checks after."""
    import logproc.localization.run as run
    from logproc.cli import main
    from logproc.io import read_results

    work = tmp_path
    truths, recipe = _floor_recordings(texture, survey, work, extra="retry_dropped = true\n")
    common = ["--quiet", "--recipe", str(recipe)]
    assert main(["map", str(work / "map.mcap"), "-o", str(work / "map"), *common]) == 0
    calls: list[list[int]] = []

    def dropping_once(states: list[FrameState], config: object) -> list[int]:
        """Frames 2-5 dropped as a contradicting stretch the first time, nothing after."""
        calls.append([i for i, s in enumerate(states) if s.localized])
        dropped = [2, 3, 4, 5] if len(calls) == 1 else []
        run._fail(states, dropped, "consensus")
        return dropped

    monkeypatch.setattr(run, "drop_stretches", dropping_once)
    out_path = work / "out.mcap"
    assert main(["localize", "--map", str(work / "map"), str(work / "mission.mcap"), "-o", str(out_path), *common]) == 0
    assert len(calls) == 2 and set(calls[0]) >= {2, 3, 4, 5}
    results = read_results(out_path)
    for k in (2, 3, 4, 5):
        assert results[k].stage == "plane" and results[k].world_from_cam is not None, k
        assert translation_error(results[k].world_from_cam, truths[k]) < 0.01, k
    retry = _stages_report(out_path)["plane_retry"]
    assert retry["frames"] == 4 and retry["plane"]["ran"] is True
    assert retry["consensus"]["stretch_poses_dropped"] == 0


def test_smoothing_noisy_frames_keeps_more_of_their_matches_with_each_other(texture: np.ndarray) -> None:
    """Two neighbouring mission frames with strong independent noise: smoothed before they are
    matched (the adjustment's ``adjust_blur_sigma``), more matches pass the homography check."""
    from logproc.frontend.config import FeaturesConfig, MatchingConfig
    from logproc.frontend.enhance.apply import GaussianBlurEnhancer
    from logproc.frontend.features import make_extractor
    from logproc.frontend.matching import make_matcher
    from logproc.localization.plane.adjust import match_neighbours

    rng = np.random.default_rng(3)
    clean = [render(texture, mission_pose(k)) for k in range(2)]
    noisy = [np.clip(im + rng.normal(0, 40, im.shape), 0, 255).astype(np.uint8) for im in clean]
    blurred = [GaussianBlurEnhancer(1.5).enhance(im) for im in noisy]
    extractor = make_extractor(FeaturesConfig(extractor="xfeat", max_keypoints=512))
    matcher = make_matcher(MatchingConfig(), "xfeat")

    def verified(images: list[np.ndarray]) -> int:
        pairs = match_neighbours([0, 1], lambda i: images[i], {0: CAMERA, 1: CAMERA}, extractor, matcher, gap=1)
        return len(pairs[0].xy_a) if pairs else 0

    assert verified(blurred) > 1.2 * verified(noisy) > 0  # 170 against 123 when written
