"""The Foxglove channels of the results MCAP: trajectory, failed-stretch events and log lines,
image annotations and match markers; decoded by the mcap library and by rosbags."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from io_fixtures import DT, T0, Spec, pose

from logproc.io import open_recording, write_results
from logproc.io.results import FrameAnnotations, failed_stretches, read_annotations
from logproc.records import LocalizationResult, LocalizationStatus

FAILED = {2, 3, 4, 7}


def _results(n: int = 9) -> list[LocalizationResult]:
    return [
        LocalizationResult(
            frame_index=i,
            stamp_ns=T0 + i * DT,
            log_time_ns=T0 + i * DT,
            status=LocalizationStatus.FAILED if i in FAILED else LocalizationStatus.ANCHOR,
            num_inliers=3 + i if i in FAILED else 100,
            num_matches=40 if i in FAILED else 200,
            stage="temporal" if i == 3 else "global_match",
            world_from_cam=None if i in FAILED else pose(i),
        )
        for i in range(n)
    ]


def _annotations(rng: np.random.Generator) -> dict[int, FrameAnnotations]:
    return {
        0: FrameAnnotations(
            keypoints_xy=rng.uniform(0, 60, (50, 2)),
            inliers_xy=rng.uniform(0, 60, (12, 2)),
            inlier_points_xyz=rng.normal(size=(12, 3)),
        ),
        1: FrameAnnotations(keypoints_xy=rng.uniform(0, 60, (7, 2))),
        5: FrameAnnotations(inlier_points_xyz=rng.normal(size=(700, 3))),  # capped lines
    }


def _decode_all(path: Path) -> tuple[str, dict[str, list[tuple[str, object]]]]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    out: dict[str, list[tuple[str, object]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders(), ProtobufDecoders()])
        profile = reader.get_header().profile
        for schema, channel, _m, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name if schema else "", decoded))
    return profile, out


def test_failed_stretches() -> None:
    stretches = failed_stretches(_results())
    assert [[r.frame_index for r in s.frames] for s in stretches] == [[2, 3, 4], [7]]
    assert stretches[0].reason == "no pose from global_match, temporal: at most 7 inliers of 40 matches"
    assert stretches[0].text().startswith("localization failed for 3 frame(s), frames 2-4 (0.20 s)")
    assert stretches[1].text().startswith("localization failed for 1 frame(s), frame 7 (0.00 s)")
    assert failed_stretches([r for r in _results() if r.frame_index not in FAILED]) == []


def test_foxglove_channels_decode_with_mcap_and_rosbags(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    path = tmp_path / "out.mcap"
    results = _results()
    notes = _annotations(np.random.default_rng(0))
    write_results(path, results, annotations=notes)
    profile, decoded = _decode_all(path)
    assert profile == "ros2"
    names = {topic: {name for name, _d in msgs} for topic, msgs in decoded.items()}
    assert names["/logproc/trajectory"] == {"foxglove_msgs/msg/PosesInFrame"}
    assert names["/logproc/log"] == {"foxglove_msgs/msg/Log"}
    assert names["/logproc/keypoints"] == {"foxglove_msgs/msg/ImageAnnotations"}
    assert names["/logproc/matches"] == {"visualization_msgs/msg/Marker"}
    assert names["/logproc/events"] == {"logproc/msg/LocalizationEvent"}

    (_n, trajectory), = decoded["/logproc/trajectory"]
    localized = [r for r in results if r.world_from_cam is not None]
    assert trajectory.frame_id == "map"  # type: ignore[attr-defined]
    assert [p.position.x for p in trajectory.poses] == pytest.approx(  # type: ignore[attr-defined]
        [r.world_from_cam.translation[0] for r in localized if r.world_from_cam]
    )
    events = [d for _n, d in decoded["/logproc/events"]]
    assert [(e.first_frame_index, e.last_frame_index, e.num_frames) for e in events] == [  # type: ignore[attr-defined]
        (2, 4, 3),
        (7, 7, 1),
    ]
    assert events[0].end.sec * 10**9 + events[0].end.nanosec == T0 + 4 * DT  # type: ignore[attr-defined]
    assert events[0].kind == "localization_failed"  # type: ignore[attr-defined]
    logs = [d for _n, d in decoded["/logproc/log"]]
    assert [m.level for m in logs] == [3, 3]  # type: ignore[attr-defined]  # WARNING
    assert "frames 2-4" in logs[0].message and "at most 7 inliers" in logs[0].message  # type: ignore[attr-defined]
    kp = decoded["/logproc/keypoints"][0][1]
    assert kp.timestamp.nanosec == T0 % 10**9  # type: ignore[attr-defined]  # the image's stamp
    first = kp.points[0].points[0]  # type: ignore[attr-defined]
    assert (first.x, first.y) == pytest.approx(tuple(notes[0].keypoints_xy[0] + 0.5))  # type: ignore[index]
    markers = [d for _n, d in decoded["/logproc/matches"]]
    assert [len(m.points) for m in markers] == [24, 2 * 300]  # type: ignore[attr-defined]
    assert markers[0].type == 5 and markers[0].header.frame_id == "map"  # type: ignore[attr-defined]

    with AnyReader([path]) as reader:  # the same file reads in rosbags, every message
        counts: dict[str, int] = {}
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts == {topic: len(msgs) for topic, msgs in decoded.items()}


def test_annotations_read_back(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    notes = _annotations(np.random.default_rng(1))
    write_results(path, _results(), annotations=notes)
    back = read_annotations(path)
    assert sorted(back) == [T0, T0 + DT, T0 + 5 * DT]
    np.testing.assert_allclose(back[T0].keypoints_xy, notes[0].keypoints_xy, atol=1e-12)  # type: ignore[arg-type]
    np.testing.assert_allclose(back[T0].inliers_xy, notes[0].inliers_xy, atol=1e-12)  # type: ignore[arg-type]
    np.testing.assert_allclose(back[T0].inlier_points_xyz, notes[0].inlier_points_xyz)  # type: ignore[arg-type]
    assert back[T0 + DT].inliers_xy is None and back[T0 + DT].inlier_points_xyz is None
    assert back[T0 + 5 * DT].inlier_points_xyz.shape == (300, 3)  # type: ignore[union-attr]
    plain = tmp_path / "plain.mcap"
    write_results(plain, _results())
    assert read_annotations(plain) == {}


def test_protobuf_input_copy_decodes_everything(
    make_recording: Callable[..., Spec], tmp_path: Path
) -> None:
    spec = make_recording("mcap-protobuf", n=4)
    out = tmp_path / "annotated.mcap"
    with open_recording(spec.path) as rec:
        write_results(out, _results(4), copy_input=rec, annotations={0: FrameAnnotations(np.ones((3, 2)))})
    profile, decoded = _decode_all(out)
    assert profile == ""
    assert {name for name, _d in decoded["/cam/image"]} == {"foxglove.CompressedImage"}
    assert len(decoded["/logproc/keypoints"]) == 1 and len(decoded["/logproc/events"]) == 1
