"""End to end on a simulated underwater mission: map, localize, the output contract."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from logproc.geometry import Pose, rotation_error_deg, translation_error
from logproc.recipes import Recipe
from logproc.records import LocalizationStatus

BLANK_FRAME = 7  # the mission frame whose image is replaced by a black one


@pytest.fixture(scope="module")
def blank_mission(simulated: object, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The mission with one frame's image replaced by a black one (written with our writer)."""
    from logproc.io import RecordingWriter, open_recording

    path = tmp_path_factory.mktemp("blank") / "mission.mcap"
    with open_recording(simulated.mission_path) as rec, RecordingWriter(path, "mcap-ros2") as out:  # type: ignore[attr-defined]
        camera = rec.camera()
        imu = list(rec.imu())
        for sample in imu:
            out.write_imu("/imu/data", sample)
        for frame in rec.frames():
            image = np.zeros_like(frame.rgb()) if frame.index == BLANK_FRAME else frame.rgb()
            out.write_camera_info("/camera/camera_info", frame.stamp_ns, frame.log_time_ns, camera, frame.frame_id)
            out.write_image("/camera/image/compressed", frame.stamp_ns, frame.log_time_ns, image, frame.frame_id)
    return path


@pytest.fixture(scope="module")
def localized(
    simulated_map: object, blank_mission: Path, test_recipe: Recipe, tmp_path_factory: pytest.TempPathFactory
) -> tuple:
    from logproc.localization.run import localize

    work = tmp_path_factory.mktemp("run")
    map_dir = simulated_map.map_dir  # type: ignore[attr-defined]
    loc = localize(blank_mission, map_dir, work / "out.mcap", test_recipe, copy_input=True, quiet=True)
    return simulated_map, loc, map_dir


def test_map_points_lie_on_the_simulated_terrain(simulated: object, localized: tuple) -> None:
    from logproc.mapping.store import open_map
    from logproc.synth.mission import load_scene

    built, _, map_dir = localized
    assert built.statistics.num_points > 500
    assert built.statistics.mean_reprojection_error_px < 1.5
    the_map = open_map(map_dir)
    scene = load_scene(simulated.out_dir)  # type: ignore[attr-defined]
    height = scene.height_at(the_map.points_xyz[:, :2])
    dz = np.abs(the_map.points_xyz[:, 2] - height)
    # 2 m altitude, f = 228 px, 0.2 m between frames: half a pixel is ~4 cm of depth for a
    # two-view point, so the points hug the surface to a few cm (a wrong convention: metres)
    assert np.median(dz) < 0.03
    assert np.mean(dz < 0.15) > 0.95


def test_the_colmap_model_names_images_as_features_h5_and_images_dir(localized: tuple) -> None:
    """hloc's convention: the model's image names are the features.h5 keys, and COLMAP's
    GUI finds each one under MAP_DIR/images (``--image_path``)."""
    import pycolmap

    from logproc.frontend.feature_cache import FeatureCache
    from logproc.mapping.store import open_map

    _, _, map_dir = localized
    model = pycolmap.Reconstruction(str(map_dir / "reconstruction"))
    names = sorted(image.name for image in model.images.values())
    assert names and all(n.endswith(".jpg") for n in names)
    with FeatureCache(map_dir / "features.h5", None, mode="r") as cache:
        assert sorted(cache.names()) == names
        for image in model.images.values():  # the model's keypoints are the file's, COLMAP pixels
            kp = cache.get(image.name).keypoints
            assert np.allclose([p.xy for p in image.points2D], kp + 0.5, atol=1e-3)
    assert all((map_dir / "images" / n).is_file() for n in names)
    assert [f.image_name for f in open_map(map_dir).frames] == [f"{f.name}.jpg" for f in open_map(map_dir).frames]


def test_mission_poses_within_tolerance(simulated: object, localized: tuple) -> None:
    _, loc, _ = localized
    gt = {s.stamp_ns: s.parent_from_child for s in simulated.mission_gt}  # type: ignore[attr-defined]
    assert len(loc.results) == len(gt)
    good = 0
    for r in loc.results:
        if r.frame_index == BLANK_FRAME:
            continue
        assert r.status is LocalizationStatus.FAILED or r.world_from_cam is not None
        if r.world_from_cam is not None:
            truth: Pose = gt[r.stamp_ns]
            good += translation_error(r.world_from_cam, truth) < 0.05 and rotation_error_deg(r.world_from_cam, truth) < 1.0
    assert good >= 0.9 * (len(gt) - 1)


def test_blank_frame_reported_failed(localized: tuple) -> None:
    _, loc, _ = localized
    blank = next(r for r in loc.results if r.frame_index == BLANK_FRAME)
    assert blank.status is LocalizationStatus.FAILED
    assert blank.world_from_cam is None


def test_output_contract_with_rosbags_and_mcap(blank_mission: Path, localized: tuple) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    _, loc, _ = localized
    with blank_mission.open("rb") as f:
        source = {
            m.log_time: m.log_time
            for _, c, m in make_reader(f).iter_messages(topics=["/camera/image/compressed"])
        }
    with AnyReader([loc.output]) as reader:
        topics = {c.topic: c for c in reader.connections}
        assert {"/logproc/camera_pose", "/logproc/localization", "/tf", "/camera/image/compressed"} <= set(topics)
        poses = []
        for con, log_time, raw in reader.messages(connections=[topics["/logproc/camera_pose"]]):
            msg = reader.deserialize(raw, con.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert msg.header.frame_id == "map"
            assert stamp == log_time and log_time in source
            poses.append(stamp)
        statuses = [
            reader.deserialize(raw, con.msgtype).status_name
            for con, _, raw in reader.messages(connections=[topics["/logproc/localization"]])
        ]
    localized_count = sum(r.world_from_cam is not None for r in loc.results)
    assert len(poses) == localized_count
    assert len(statuses) == len(loc.results) and "failed" in statuses


def test_map_by_sfm_recovers_the_survey_path_up_to_similarity(
    simulated: object, test_recipe: Recipe, tmp_path: Path
) -> None:
    from logproc.mapping.build import build_map
    from logproc.mapping.store import MapFrame, read_map_json

    map_dir = tmp_path / "sfm_map"
    built = build_map(simulated.map_path, map_dir, test_recipe, quiet=True, sfm=True)  # type: ignore[attr-defined]
    info = read_map_json(map_dir)
    assert info["poses"]["source"] == "sfm"
    frames = [MapFrame.from_json(f) for f in info["frames"]]
    gt = {s.stamp_ns: s.parent_from_child.translation for s in simulated.map_gt}  # type: ignore[attr-defined]
    assert len(frames) >= 0.8 * len(gt)
    assert built.statistics.num_points > 100
    est = np.array([f.world_from_cam.translation for f in frames])
    ref = np.array([gt[f.stamp_ns] for f in frames])
    # similarity alignment (Umeyama) of the SfM path onto the ground truth
    mu_e, mu_r = est.mean(0), ref.mean(0)
    u, d, vt = np.linalg.svd((ref - mu_r).T @ (est - mu_e) / len(est))
    flip = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ flip @ vt
    scale = np.trace(np.diag(d) @ flip) / ((est - mu_e) ** 2).sum(1).mean()
    aligned = (est - mu_e) @ rot.T * scale + mu_r
    extent = np.linalg.norm(ref.max(0) - ref.min(0))
    assert np.median(np.linalg.norm(aligned - ref, axis=1)) < 0.02 * extent


class _Described:
    def __init__(self, **description: str) -> None:
        self.description = description

    def enhance(self, image: np.ndarray) -> np.ndarray:
        return image

    def describe(self) -> dict[str, str]:
        return self.description


def test_the_mission_feature_cache_is_named_after_a_learned_enhancer() -> None:
    from logproc.localization.localizer import feature_cache_name
    from logproc.recipes import load_recipe

    learned = load_recipe("default", {"enhance": {"method": "learned"}})
    one, other = _Described(method="learned", sha256="a"), _Described(method="learned", sha256="b")
    names = {feature_cache_name(learned, enhancer=e) for e in (one, other, None)}
    assert len(names) == 3  # another model file: other features
    assert feature_cache_name(learned, 3, enhancer=one).endswith("-chunk0003.h5")
    clahe = load_recipe("default", {"enhance": {"method": "clahe"}})
    # the recipe already names a classical enhancer: the name stays as before
    assert feature_cache_name(clahe, enhancer=one) == feature_cache_name(clahe)
