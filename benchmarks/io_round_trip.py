"""Round trip on a bench case: results -> MCAP -> rosbags / mcap / ``logproc export`` -> same poses.

The query GT poses (``query_gt.tum``) play the results: one LocalizationResult per query frame
(every 5th failed, without a pose), written with ``write_results`` with the query recording
copied through. The output is read back with rosbags ``AnyReader``, with the ``mcap`` library
(+ mcap-ros2-support) and exported with ``logproc export --format tum``; each must give the
written poses (max translation / rotation difference printed), and the copied channels must
equal the input's bytes.

    python benchmarks/io_round_trip.py [--bench-dir DIR] [--case pool_survey]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
from pathlib import Path

from logproc.cli import main as logproc_main
from logproc.geometry import Pose, join_stamp, translation_error
from logproc.io import open_recording, read_results, read_tum, write_results
from logproc.records import LocalizationResult, LocalizationStatus

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BENCH = ROOT.parent / "shared" / "bench"


def worst(a: list[tuple[int, Pose]], b: list[tuple[int, Pose]]) -> tuple[bool, float, float]:
    """(same stamps, max translation diff m, max rotation-matrix element diff)."""
    same = [s for s, _ in a] == [s for s, _ in b]
    dt = max((translation_error(p, q) for (_, p), (_, q) in zip(a, b, strict=False)), default=0.0)
    dr = max(
        (float(abs(p.rotation - q.rotation).max()) for (_, p), (_, q) in zip(a, b, strict=False)),
        default=0.0,
    )
    return same and len(a) == len(b), dt, dr


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--bench-dir", type=Path, default=Path(os.environ.get("LOGPROC_BENCH_DIR", DEFAULT_BENCH))
    )
    parser.add_argument("--case", default="pool_survey")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "io_round_trip.json"
    )
    args = parser.parse_args()
    case = args.bench_dir / args.case
    gt = read_tum(case / "query_gt.tum")
    results = [
        LocalizationResult(
            frame_index=i,
            stamp_ns=s.stamp_ns,
            log_time_ns=s.stamp_ns,
            status=LocalizationStatus.FAILED if i % 5 == 4 else LocalizationStatus.ANCHOR,
            num_inliers=0 if i % 5 == 4 else 100,
            num_matches=200,
            stage="global_match",
            world_from_cam=None if i % 5 == 4 else s.parent_from_child,
        )
        for i, s in enumerate(gt)
    ]
    written = [(r.stamp_ns, r.world_from_cam) for r in results if r.world_from_cam is not None]
    report: dict[str, object] = {"command": " ".join(["python", *sys.argv]), "case": args.case}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.mcap"
        annotated = Path(tmp) / "annotated.mcap"
        query = next(case.glob("query.*"))
        with open_recording(query) as rec:
            encodings = {t.encoding for t in rec.topics()}
            inputs = sorted(
                (m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in rec.raw_messages()
            )
            write_results(out, results, metadata={"config": {"case": args.case}})
            # ROS 1 inputs become ROS 2 cdr on copy by default; keep the bytes to compare them.
            write_results(annotated, results, copy_input=rec, convert_ros1=False)
        # rosbags
        from rosbags.highlevel import AnyReader

        with AnyReader([out]) as reader:
            conn = next(c for c in reader.connections if c.topic == "/logproc/camera_pose")
            rosbags_poses = []
            for _c, _t, raw in reader.messages([conn]):
                m = reader.deserialize(raw, conn.msgtype)
                p, q = m.pose.position, m.pose.orientation  # type: ignore[attr-defined]
                stamp = join_stamp(m.header.stamp.sec, m.header.stamp.nanosec)  # type: ignore[attr-defined]
                rosbags_poses.append(
                    (stamp, Pose.from_quat_xyzw((q.x, q.y, q.z, q.w), (p.x, p.y, p.z)))
                )
        # mcap library
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        mcap_poses = []
        with out.open("rb") as f:
            reader2 = make_reader(f, decoder_factories=[DecoderFactory()])
            for _s, ch, _msg, dec in reader2.iter_decoded_messages():
                if ch.topic == "/logproc/camera_pose":
                    p, q = dec.pose.position, dec.pose.orientation
                    stamp = join_stamp(dec.header.stamp.sec, dec.header.stamp.nanosec)
                    pose = Pose.from_quat_xyzw((q.x, q.y, q.z, q.w), (p.x, p.y, p.z))
                    mcap_poses.append((stamp, pose))
        copied = []
        with annotated.open("rb") as f:
            for _s, ch, msg in make_reader(f).iter_messages():
                if not ch.topic.startswith(("/logproc", "/tf")):
                    copied.append((ch.topic, msg.data, msg.log_time, msg.publish_time))
        # logproc export
        tum = Path(tmp) / "est.tum"
        with contextlib.redirect_stderr(io.StringIO()):
            rc = logproc_main(
                ["export", str(out), "--topic", "/logproc/camera_pose", "-o", str(tum), "-q"]
            )
        exported = [(s.stamp_ns, s.parent_from_child) for s in read_tum(tum)] if rc == 0 else []
        back = read_results(out)
        checks = {
            "rosbags": worst(written, rosbags_poses),
            "mcap": worst(written, mcap_poses),
            "logproc_export_tum": worst(written, exported),
            "read_results": worst(
                written, [(r.stamp_ns, r.world_from_cam) for r in back if r.world_from_cam]
            ),
        }
        report["input_encodings"] = sorted(encodings)
        report["results"] = len(results)
        report["localized"] = len(written)
        report["read_results_statuses_equal"] = [r.status for r in back] == [
            r.status for r in results
        ]
        report["copied_messages"] = len(copied)
        report["copied_equal_input"] = sorted(copied) == inputs
        report["checks"] = {
            k: {"same_stamps": v[0], "max_translation_m": v[1], "max_rotation_deg": v[2]}
            for k, v in checks.items()
        }
    ok = bool(report["copied_equal_input"]) and bool(report["read_results_statuses_equal"])
    for name, (same, dt, dr) in checks.items():
        print(
            f"{name:>20}: same stamps {same}, max diff {dt:.3g} m translation, {dr:.3g} rotation matrix"
        )
        ok = ok and same and dt < 1e-12 and dr < 1e-12
    print(
        f"copied {report['copied_messages']} input messages, equal to the input: {report['copied_equal_input']}"
    )
    print(
        f"statuses read back equal: {report['read_results_statuses_equal']}; round trip {'ok' if ok else 'FAILED'}"
    )
    report["ok"] = ok
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2, default=float) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
