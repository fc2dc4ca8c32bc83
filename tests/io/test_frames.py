"""Frames and sensors: the map poses' extrinsic (file, ``tf:FRAME``, ``/tf_static`` auto), the
warning for a body pose topic, split accel + gyro IMU topics merged, the IMU's rotation into
the camera's axes."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
from io_fixtures import CAM, DT, T0, image, pose

from logproc.cli import main
from logproc.errors import RecordingError
from logproc.geometry import Pose, exp_so3, rotation_error_deg, translation_error
from logproc.io import (
    Extrinsic,
    RecordingWriter,
    open_recording,
    read_extrinsic,
    write_extrinsic,
    write_tum,
)
from logproc.io.imu_merge import MergeCounts, merge_split_imu, split_imu_pair
from logproc.io.options import add_recording_options, read_options
from logproc.io.recording import ReadOptions
from logproc.localization.imu import imu_at_frames
from logproc.records import ImuSample, PoseSample

#: body_from_cam: the camera 5 cm ahead of and 2 cm above the body, axes turned 90 deg about z
#: then tilted (EuRoC-like: not a symmetric rotation, so a wrong direction shows)
BODY_FROM_CAM = Pose(exp_so3(np.array([0.2, -0.1, np.pi / 2])), np.array([0.05, -0.01, 0.02]))


def _same(a: Pose, b: Pose) -> bool:
    return translation_error(a, b) < 1e-6 and rotation_error_deg(a, b) < 1e-4


def _write(
    path: Path,
    *,
    n: int = 4,
    fmt: str = "mcap-ros2",
    cam_frame: str = "cam0",
    pose_topic: str | None = "/gt/body_pose",
    static: list[PoseSample] | None = None,
    tf_child: str | None = None,
    imu_frame: str | None = None,
) -> Path:
    """Frames of ``cam_frame``; world_from_body poses as a PoseStamped topic and/or as dynamic
    TF world -> ``tf_child``; ``static`` on /tf_static; an IMU in ``imu_frame``."""
    with RecordingWriter(path, fmt) as w:  # type: ignore[arg-type]
        if static:
            w.write_tf("/tf_static", static, static=True)
        for i in range(n):
            t = T0 + i * DT
            w.write_camera_info("/cam0/camera_info", t, t, CAM, cam_frame)
            w.write_image("/cam0/image_raw", t, t, image(i), cam_frame, encoding="png")
            if pose_topic is not None:
                w.write_pose(pose_topic, PoseSample(t, t, "world", "", pose(i)))
            if tf_child is not None:
                w.write_tf("/tf", [PoseSample(t, t, "world", tf_child, pose(i))])
            if imu_frame is not None:
                for k in range(4):
                    ti = t + k * DT // 4
                    w.write_imu(
                        "/imu0",
                        ImuSample(ti, ti, imu_frame, np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 9.81])),
                    )
    return path


def _static(parent: str, child: str, parent_from_child: Pose = BODY_FROM_CAM) -> list[PoseSample]:
    return [PoseSample(T0, T0, parent, child, parent_from_child)]


# -- map poses' extrinsic ------------------------------------------------------------------


def test_extrinsic_file_round_trip_and_formats(tmp_path: Path) -> None:
    path = tmp_path / "body_from_cam.yaml"
    write_extrinsic(path, BODY_FROM_CAM, parent_frame="imu0", child_frame="cam0")
    assert _same(read_extrinsic(path), BODY_FROM_CAM)
    q = BODY_FROM_CAM.quat_xyzw
    t = BODY_FROM_CAM.translation
    as_json = tmp_path / "e.json"
    as_json.write_text(
        f'{{"translation_xyz": [{t[0]}, {t[1]}, {t[2]}], "quat_xyzw": [{q[0]}, {q[1]}, {q[2]}, {q[3]}]}}'
    )
    assert _same(read_extrinsic(as_json), BODY_FROM_CAM)
    spec = Extrinsic.parse(str(path))
    assert spec.mode == "file" and spec.body_from_cam is not None
    assert Extrinsic.parse(None).mode == "auto" and Extrinsic.parse("none").mode == "none"
    assert Extrinsic.parse("tf:imu0") == Extrinsic("tf", frame="imu0")


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("translation_xyz: [0, 0, 0]\n", "missing quat_xyzw"),
        ("translation_xyz: [0, 0]\nquat_xyzw: [0, 0, 0, 1]\n", "translation_xyz needs a list of 3"),
        ("translation_xyz: [0, 0, 0]\nquat_xyzw: [0, 0, 0, 0]\n", "zero or non-finite norm"),
        ("translation_xyz: [0, 0, 0]\nquat_xyzw: [0, 0, 0, 1]\nrotation: 1\n", "unknown key(s) rotation"),
        ("translation_xyz: [0, 0, a]\nquat_xyzw: [0, 0, 0, 1]\n", "non-numeric"),
        ("translation_xyz: [0, 0, 0\n", "not valid YAML"),
        ("- 1\n- 2\n", "must hold a mapping"),
    ],
)
def test_bad_extrinsic_file_is_one_line_naming_it(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(RecordingError) as info:
        Extrinsic.parse(str(path), "--extrinsic")
    line = info.value.one_line()
    assert str(path) in line and problem in line and "\n" not in line


def test_bad_extrinsic_on_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _write(tmp_path / "rec.mcap")
    assert main(["info", str(rec), "--extrinsic", str(tmp_path / "nope.yaml")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.yaml: --extrinsic file not found" in err[0]


def test_extrinsic_from_file_changes_topic_and_tum_poses(tmp_path: Path) -> None:
    rec = _write(tmp_path / "rec.mcap")
    efile = tmp_path / "body_from_cam.yaml"
    write_extrinsic(efile, BODY_FROM_CAM)
    with open_recording(rec, extrinsic=Extrinsic.parse(str(efile))) as r:
        got = list(r.camera_poses())
        assert r.report().warnings() == []  # the extrinsic resolves it: no warning
    assert len(got) == 4
    for i, s in enumerate(got):
        assert _same(s.parent_from_child, pose(i) @ BODY_FROM_CAM)
        assert s.child_frame_id == "cam0" and s.frame_id == "world"
    tum = tmp_path / "body.tum"
    write_tum(tum, [PoseSample(T0 + i * DT, T0 + i * DT, "world", "", pose(i)) for i in range(4)])
    options = ReadOptions(pose_file=tum, extrinsic=Extrinsic.parse(efile))
    with options.open(rec, with_poses=False) as r:
        from_file = list(r.camera_poses())
    assert all(_same(s.parent_from_child, pose(i) @ BODY_FROM_CAM) for i, s in enumerate(from_file))
    with ReadOptions(pose_file=tum).open(rec, with_poses=False) as r:  # TUM: world_from_cam
        plain = list(r.camera_poses())
        assert r.report().warnings() == []
    assert all(_same(s.parent_from_child, pose(i)) for i, s in enumerate(plain))


def test_extrinsic_auto_from_tf_static(tmp_path: Path) -> None:
    """Poses of a named frame (TF world -> imu0) go through /tf_static imu0 -> cam0."""
    rec = _write(tmp_path / "rec.mcap", pose_topic=None, static=_static("imu0", "cam0"), tf_child="imu0")
    with open_recording(rec, tf_frames=("world", "imu0")) as r:
        got = list(r.camera_poses())
        raw = list(r.poses())
        assert r.report().warnings() == []
    assert len(got) == 4
    assert all(_same(s.parent_from_child, pose(i)) for i, s in enumerate(raw))
    assert all(_same(s.parent_from_child, pose(i) @ BODY_FROM_CAM) for i, s in enumerate(got))
    assert {s.child_frame_id for s in got} == {"cam0"}
    # a chain of static transforms composes: base -> imu0 -> cam0
    lever = Pose(exp_so3(np.array([0.0, 0.0, 0.3])), np.array([0.1, 0.2, 0.3]))
    chain = [*_static("imu0", "cam0"), *_static("base", "imu0", lever)]
    rec2 = _write(tmp_path / "chain.mcap", pose_topic=None, static=chain, tf_child="base")
    with open_recording(rec2, tf_frames=("world", "base")) as r:
        got2 = list(r.camera_poses())
    assert all(_same(s.parent_from_child, pose(i) @ lever @ BODY_FROM_CAM) for i, s in enumerate(got2))
    # "none": the poses are taken as they are
    with open_recording(rec, tf_frames=("world", "imu0"), extrinsic=Extrinsic.parse("none")) as r:
        assert all(_same(s.parent_from_child, pose(i)) for i, s in enumerate(r.camera_poses()))


def test_extrinsic_tf_frame_for_poses_without_a_frame(tmp_path: Path) -> None:
    rec = _write(tmp_path / "rec.bag", fmt="bag1", static=_static("imu0", "cam0"))
    with open_recording(rec, extrinsic=Extrinsic.parse("tf:imu0")) as r:
        got = list(r.camera_poses())
        assert r.report().warnings() == []
    assert all(_same(s.parent_from_child, pose(i) @ BODY_FROM_CAM) for i, s in enumerate(got))
    with open_recording(rec, extrinsic=Extrinsic.parse("tf:base")) as r, pytest.raises(RecordingError) as info:
        list(r.camera_poses())
    assert "no /tf_static transform base -> cam0" in info.value.one_line()


def test_warning_for_a_body_pose_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """EuRoC: /gt/body_pose (PoseStamped, frame world) and /tf_static imu0 -> cam0."""
    rec = _write(tmp_path / "euroc.mcap", static=_static("imu0", "cam0"))
    with open_recording(rec) as r:
        got = list(r.camera_poses())
        warnings = r.report().warnings()
    assert all(_same(s.parent_from_child, pose(i)) for i, s in enumerate(got))  # unchanged
    assert len(warnings) == 1
    assert "/gt/body_pose" in warnings[0] and "cam0" in warnings[0] and "imu0" in warnings[0]
    assert "--extrinsic FILE" in warnings[0] and "--extrinsic tf:imu0" in warnings[0]
    # the CLI says it too (info resolves the map poses' frames)
    assert main(["info", str(rec)]) == 0
    err = capsys.readouterr().err
    assert "logproc: warning:" in err and "/gt/body_pose" in err and "--extrinsic FILE" in err

    # no TF at all: the topic's name says body
    plain = _write(tmp_path / "plain.mcap")
    with open_recording(plain) as r:
        list(r.camera_poses())
        assert any("/gt/body_pose" in w and "--extrinsic FILE" in w for w in r.report().warnings())
    # a named frame nothing links to the camera
    unlinked = _write(tmp_path / "unlinked.mcap", pose_topic=None, tf_child="base")
    with open_recording(unlinked, tf_frames=("world", "base")) as r:
        list(r.camera_poses())
        (line,) = r.report().warnings()
    assert "frame base, not of the camera frame cam0" in line and "--extrinsic FILE" in line
    # a camera pose topic: no warning
    cam = _write(tmp_path / "cam.mcap", pose_topic="/gt/camera_pose")
    with open_recording(cam) as r:
        list(r.camera_poses())
        assert r.report().warnings() == []


def test_read_options_parses_the_extrinsic_options(tmp_path: Path) -> None:
    efile = tmp_path / "e.yaml"
    write_extrinsic(efile, BODY_FROM_CAM)
    parser = argparse.ArgumentParser()
    add_recording_options(parser, extrinsics=True)
    args = parser.parse_args(["--extrinsic", str(efile), "--imu-extrinsic", "tf:imu0"])
    options = read_options(args)
    assert options.extrinsic.mode == "file" and options.extrinsic.body_from_cam is not None
    assert options.imu_extrinsic == Extrinsic("tf", frame="imu0")
    assert read_options(parser.parse_args([])).extrinsic.mode == "auto"


def test_map_is_rebuilt_when_the_extrinsic_changes(tmp_path: Path) -> None:
    from logproc.mapping.build import _poses_key

    efile = tmp_path / "e.yaml"
    write_extrinsic(efile, BODY_FROM_CAM)
    assert _poses_key(ReadOptions()) == ""
    keys = {
        _poses_key(ReadOptions(extrinsic=Extrinsic.parse(efile))),
        _poses_key(ReadOptions(extrinsic=Extrinsic.parse("none"))),
        _poses_key(ReadOptions(extrinsic=Extrinsic.parse("tf:imu0"))),
    }
    assert len(keys) == 3 and "" not in keys


# -- split accel / gyro IMU ----------------------------------------------------------------


def _accel(t_ns: int) -> np.ndarray:
    """A specific force linear in time (so linear interpolation is exact)."""
    s = (t_ns - T0) * 1e-9
    return np.array([1.0 + 2.0 * s, -0.5 * s, 9.81])


def _write_realsense(path: Path, fmt: str, seconds: float = 0.5) -> tuple[list[int], list[int]]:
    """RealSense-style split IMU: accel at 62.5 Hz, gyro at 200 Hz, each with the other half
    zero; one camera frame at the start."""
    accel_t = [T0 + 3_000_000 + k * 16_000_000 for k in range(int(seconds * 62.5))]
    gyro_t = [T0 + k * 5_000_000 for k in range(int(seconds * 200))]
    events = sorted([(t, "accel") for t in accel_t] + [(t, "gyro") for t in gyro_t])
    with RecordingWriter(path, fmt) as w:  # type: ignore[arg-type]
        w.write_camera_info("/camera/color/camera_info", T0, T0, CAM, "camera_color_optical_frame")
        w.write_image("/camera/color/image_raw", T0, T0, image(0), "camera_color_optical_frame", encoding="png")
        for t, kind in events:
            if kind == "accel":
                w.write_imu(
                    "/camera/accel/sample",
                    ImuSample(t, t, "camera_accel_optical_frame", np.zeros(3), _accel(t)),
                )
            else:
                rate = np.array([0.1, 0.2, 0.3]) * (t - T0) * 1e-9
                w.write_imu("/camera/gyro/sample", ImuSample(t, t, "camera_gyro_optical_frame", rate, np.zeros(3)))
    return accel_t, gyro_t


@pytest.mark.parametrize("fmt", ["mcap-ros2", "bag1"])
def test_split_imu_opens_as_one_stream(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / ("rs.bag" if fmt == "bag1" else "rs.mcap")
    accel_t, gyro_t = _write_realsense(path, fmt)
    with open_recording(path) as r:
        d = r.detected()
        assert (d.imu, d.imu_accel) == ("/camera/gyro/sample", "/camera/accel/sample")
        samples = list(r.imu())
        assert r.report().warnings() == []
    # every gyro stamp within the accel span, or within 50 ms of its ends, is kept
    assert [s.stamp_ns for s in samples] == gyro_t
    for s in samples:
        t = min(max(s.stamp_ns, accel_t[0]), accel_t[-1])  # held at the ends
        np.testing.assert_allclose(s.linear_acceleration_xyz, _accel(t), atol=1e-9)
        np.testing.assert_allclose(s.angular_velocity_xyz, np.array([0.1, 0.2, 0.3]) * (s.stamp_ns - T0) * 1e-9)
        assert s.frame_id == "camera_gyro_optical_frame" and s.orientation_quat_xyzw is None
    # asking for one of them reads that topic alone
    with open_recording(path, imu_topic="/camera/gyro/sample") as r:
        assert r.detected().imu_accel is None
        assert len(list(r.imu())) == len(gyro_t)


def test_merge_split_imu_drops_and_counts_gyro_without_accel() -> None:
    def sample(t: int, acc: float = 0.0) -> ImuSample:
        return ImuSample(t, t, "f", np.array([1.0, 0, 0]), np.array([acc, 0, 0]))

    ms = 1_000_000
    events = [("gyro", sample(0)), ("accel", sample(100 * ms, 1.0)), ("gyro", sample(110 * ms)),
              ("accel", sample(120 * ms, 3.0)), ("gyro", sample(120 * ms)), ("gyro", sample(300 * ms))]
    counts = MergeCounts()
    out = list(merge_split_imu(events, counts, hold_ns=50 * ms))
    assert [s.stamp_ns for s in out] == [110 * ms, 120 * ms]
    assert [float(s.linear_acceleration_xyz[0]) for s in out] == [2.0, 3.0]
    assert counts.dropped_gyro == 2
    assert split_imu_pair(["/camera/accel/sample", "/camera/gyro/sample"]) == (
        "/camera/accel/sample", "/camera/gyro/sample",
    )
    assert split_imu_pair(["/imu0", "/imu1"]) is None
    assert split_imu_pair(["/camera/accel/sample", "/camera/gyro/sample", "/imu"]) is None


def test_several_whole_imus_stay_ambiguous(tmp_path: Path) -> None:
    path = tmp_path / "two.mcap"
    with RecordingWriter(path, "mcap-ros2") as w:
        w.write_image("/cam0/image_raw", T0, T0, image(0), "cam0", encoding="png")
        for topic in ("/imu0", "/imu1"):
            w.write_imu(topic, ImuSample(T0, T0, "imu", np.zeros(3), np.zeros(3)))
    with open_recording(path) as r, pytest.raises(RecordingError) as info:
        list(r.imu())
    assert "several IMU topics" in info.value.one_line()


# -- IMU rotation into the camera's axes ---------------------------------------------------


def test_imu_rotation_from_tf_static_is_applied(tmp_path: Path) -> None:
    rec = _write(tmp_path / "rec.mcap", pose_topic=None, static=_static("imu0", "cam0"), imu_frame="imu0")
    with open_recording(rec) as r:
        cam_from_imu = r.cam_from_imu()
        assert r.imu_frame_id() == "imu0" and r.camera_frame_id() == "cam0"
        at = imu_at_frames([T0 + DT, T0 + 2 * DT], r.imu(), cam_from_imu=cam_from_imu)
        assert r.report().warnings() == []
    np.testing.assert_allclose(cam_from_imu.rotation, BODY_FROM_CAM.rotation.T, atol=1e-9)
    with open_recording(rec) as r:
        assert r.imu_axes_known()  # from /tf_static: the IMU checks may judge by it
    up_cam = BODY_FROM_CAM.rotation.T @ np.array([0.0, 0.0, 1.0])
    assert at.up[0] is not None
    np.testing.assert_allclose(at.up[0], up_cam, atol=1e-9)
    # the gyro too: attitude from frame 0 to frame 1 turns about the camera-frame axis
    att0, att1 = at.attitude[0], at.attitude[1]
    assert att0 is not None and att1 is not None
    rel = att0.T @ att1
    expected = exp_so3(BODY_FROM_CAM.rotation.T @ np.array([0.0, 0.0, 0.5]) * DT * 1e-9)
    np.testing.assert_allclose(rel, expected, atol=1e-9)
    # without cam_from_imu the IMU axes are taken as the camera's
    with open_recording(rec) as r:
        plain = imu_at_frames([T0 + DT], r.imu())
    assert plain.up[0] is not None
    np.testing.assert_allclose(plain.up[0], [0.0, 0.0, 1.0], atol=1e-9)


def test_imu_rotation_from_file_and_warning_without_tf(tmp_path: Path) -> None:
    rec = _write(tmp_path / "rec.mcap", pose_topic=None, imu_frame="imu0")
    with open_recording(rec) as r:
        assert _same(r.cam_from_imu(), Pose.identity())
        assert not r.imu_axes_known()  # assumed: the IMU checks judge nothing by it
        (line,) = r.report().warnings()
    assert "IMU frame imu0 is not the camera frame cam0" in line and "--imu-extrinsic FILE" in line
    efile = tmp_path / "imu_from_cam.yaml"
    write_extrinsic(efile, BODY_FROM_CAM)
    with open_recording(rec, imu_extrinsic=Extrinsic.parse(efile)) as r:
        assert _same(r.cam_from_imu(), BODY_FROM_CAM.inverse())
        assert r.imu_axes_known()
        assert r.report().warnings() == []
    with open_recording(rec, imu_extrinsic=Extrinsic.parse("none")) as r:
        assert _same(r.cam_from_imu(), Pose.identity()) and r.report().warnings() == []


def test_map_poses_go_through_the_extrinsic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``build_map`` takes its poses from ``camera_poses``; ``logproc map`` refuses a bad file
    in one line before any work."""
    from logproc.mapping.build import _pose_samples

    rec = _write(tmp_path / "rec.mcap", pose_topic=None, static=_static("imu0", "cam0"), tf_child="imu0")
    options = ReadOptions(tf_frames=("world", "imu0"))
    with options.open(rec) as r:
        got = _pose_samples(r, options, sfm=False)
    assert all(_same(s.parent_from_child, pose(i) @ BODY_FROM_CAM) for i, s in enumerate(got))
    bad = tmp_path / "bad.yaml"
    bad.write_text("translation_xyz: [0, 0, 0]\nquat_xyzw: [0, 0, 1]\n")
    assert main(["map", str(rec), "-o", str(tmp_path / "map"), "--extrinsic", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"logproc: error: {bad}: --extrinsic file: quat_xyzw needs a list of 4 numbers "
                   "(a YAML file with translation_xyz: [x, y, z] (metres) and quat_xyzw: [x, y, z, w] "
                   "(body_from_cam; optional parent_frame, child_frame))"]
    assert not (tmp_path / "map").exists()


# -- eval: ground truth of a body ------------------------------------------------------------
def test_eval_takes_a_body_ground_truth_through_the_extrinsic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """GT as world_from_body with /tf_static imu0 -> cam0; the estimate is the camera's."""
    import json

    camera_tum = tmp_path / "est.tum"
    write_tum(camera_tum, [PoseSample(T0 + i * DT, T0 + i * DT, "world", "cam0", pose(i) @ BODY_FROM_CAM) for i in range(4)])
    body_gt = _write(tmp_path / "euroc.mcap", static=_static("imu0", "cam0"))

    def scored(*extra: str) -> dict[str, object]:
        out = tmp_path / "report.json"
        assert main(["eval", str(camera_tum), "--gt", str(body_gt), "--json", str(out), "-q", *extra]) == 0
        report: dict[str, object] = json.loads(out.read_text())
        return report

    through = scored("--extrinsic", "tf:imu0")
    assert through["ape"]["translation_part_m"]["max"] < 1e-6  # type: ignore[index]
    assert "warning" not in capsys.readouterr().err
    as_is = scored("--extrinsic", "none")
    assert as_is["ape"]["translation_part_m"]["max"] > 0.01  # type: ignore[index]
    scored()  # auto: a PoseStamped names no frame; the reader says how to fix it
    err = capsys.readouterr().err
    assert "logproc eval: warning:" in err and "--extrinsic tf:imu0" in err
    # a TUM ground truth of the body: only a file gives its extrinsic
    body_tum = tmp_path / "gt.tum"
    write_tum(body_tum, [PoseSample(T0 + i * DT, T0 + i * DT, "world", "imu0", pose(i)) for i in range(4)])
    efile = tmp_path / "body_from_cam.yaml"
    write_extrinsic(efile, BODY_FROM_CAM)
    out = tmp_path / "tum.json"
    assert main(["eval", str(camera_tum), "--gt", str(body_tum), "--extrinsic", str(efile), "--json", str(out), "-q"]) == 0
    assert json.loads(out.read_text())["ape"]["translation_part_m"]["max"] < 1e-6
    assert main(["eval", str(camera_tum), "--gt", str(body_tum), "--extrinsic", "tf:imu0", "-q"]) == 1
    assert "needs a recording's /tf_static" in capsys.readouterr().err


def test_export_writes_the_camera_poses_through_the_extrinsic(tmp_path: Path) -> None:
    from logproc.io.pose_files import read_tum

    rec = _write(tmp_path / "euroc.mcap", static=_static("imu0", "cam0"))
    assert main(["export", str(rec), "--topic", "/gt/body_pose", "-o", str(tmp_path / "body.tum"), "-q"]) == 0
    assert main(["export", str(rec), "--topic", "/gt/body_pose", "--extrinsic", "tf:imu0", "-o", str(tmp_path / "cam.tum"), "-q"]) == 0
    body, cam = read_tum(tmp_path / "body.tum"), read_tum(tmp_path / "cam.tum")
    assert all(_same(s.parent_from_child, pose(i)) for i, s in enumerate(body))  # as they are
    assert all(_same(s.parent_from_child, pose(i) @ BODY_FROM_CAM) for i, s in enumerate(cam))
