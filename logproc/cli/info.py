"""``logproc info REC``: topics, types, counts, rates, duration, detected streams, intrinsics."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
from typing import Any

from logproc.cli._json import add_json_option, emit_json, to_stdout
from logproc.errors import RecordingError
from logproc.geometry import sec_text_from_ns
from logproc.io.options import add_recording_options, open_from_args
from logproc.io.recording import Recording, StampCheck

EXAMPLES = """\
  logproc info mission.mcap                    # topics, types, counts, rates, detected streams
  logproc info mission.bag --check             # also decode every stream, check chunk CRCs
  logproc info run.bag --json                  # one JSON object on stdout (--json FILE.json: a file)
  logproc info survey.mcap --camera-topic /cam0/image_raw --calibration cam.yaml
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", help="an .mcap / ROS 1 .bag file or a ROS 2 bag folder")
    add_json_option(parser, "the summary")
    parser.add_argument(
        "--check",
        action="store_true",
        help="decode every message of every camera, camera-info, IMU, pose and TF topic and check "
        "MCAP chunk CRCs: count corrupt frames, lost messages and bad stamps",
    )
    add_recording_options(parser, decimation=False, extrinsics=True)


def _summary(rec: Recording, check: bool, quiet: bool) -> dict[str, Any]:
    topics = rec.topics()
    det = rec.detected()
    firsts = [t.first_log_time_ns for t in topics if t.first_log_time_ns is not None]
    lasts = [t.last_log_time_ns for t in topics if t.last_log_time_ns is not None]
    start, end = (min(firsts), max(lasts)) if firsts else (None, None)
    out: dict[str, Any] = {
        "path": str(rec.path),
        "container": rec.kind,
        "messages": rec.message_count(),
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) / 1e9 if start is not None and end is not None else 0.0,
        "topics": [
            {
                "name": t.name,
                "msgtype": t.msgtype,
                "encoding": t.encoding,
                "count": t.count,
                "rate_hz": t.rate_hz,
                "first_log_time_ns": t.first_log_time_ns,
                "last_log_time_ns": t.last_log_time_ns,
            }
            for t in topics
        ],
    }
    out.update(rec.container_details())
    camera_enc = rec.image_encoding(det.camera) if det.camera else None
    out["detected"] = {
        "camera": det.camera,
        "camera_encoding": camera_enc,
        "camera_candidates": det.camera_candidates,
        "camera_info": det.camera_info,
        "camera_info_candidates": det.camera_info_candidates,
        "imu": det.imu,
        "imu_candidates": det.imu_candidates,
        "imu_accel": det.imu_accel,
        "poses": det.poses,
        "tf": det.tf,
    }
    out["frames"] = _frames(rec)
    if rec.options.calibration_file is not None:
        rec.camera()  # a calibration file the user gave must be valid: fail here if not
    try:
        cam = rec.camera()
        out["intrinsics"] = {
            "source": str(rec.options.calibration_file or det.camera_info),
            "width": cam.width,
            "height": cam.height,
            "fx": cam.fx,
            "fy": cam.fy,
            "cx": cam.cx,
            "cy": cam.cy,
            "distortion_model": cam.distortion_model,
            "distortion": list(cam.distortion),
        }
    except RecordingError as err:
        out["intrinsics"] = None
        out["intrinsics_problem"] = err.message + (f"; {err.hint}" if err.hint else "")
    if check:
        out["check"] = _check(rec, quiet)
        cameras = [t for t, c in out["check"].items() if c["role"] == "camera"]
        chosen = det.camera or (cameras[0] if len(cameras) == 1 else None)
        out["decoded_frames"] = out["check"][chosen]["decoded"] if chosen else None
    report = rec.report()
    out["metadata"] = sorted(rec.metadata())
    out["report"] = {
        "truncated": report.truncated,
        "recovered_messages": report.recovered_messages,
        "lost_messages": report.lost_messages,
        "corrupt_frames": report.corrupt_frames,
        "duplicate_stamps": report.duplicate_stamps,
        "out_of_order_stamps": report.out_of_order_stamps,
    }
    out["warnings"] = report.warnings()
    return out


def _frames(rec: Recording) -> dict[str, Any]:
    """The camera and IMU frames and how the extrinsics resolve (their warnings go to the read
    report): ``imu_rotation_deg`` is the angle of cam_from_imu."""
    from logproc.geometry import rotation_angle_deg

    det = rec.detected()
    out: dict[str, Any] = {"camera": rec.camera_frame_id() or None, "imu": None, "imu_rotation_deg": None}
    if det.imu is not None:
        out["imu"] = rec.imu_frame_id() or None
        out["imu_rotation_deg"] = rotation_angle_deg(rec.cam_from_imu().rotation)
    if det.poses or rec.options.pose_topic or rec.options.tf_frames:
        with contextlib.suppress(RecordingError):
            first = next(iter(rec.camera_poses()), None)
            out["poses_child_frame"] = first.child_frame_id if first is not None else None
    return out


@dataclasses.dataclass
class _Stream:
    role: str
    messages: int = 0
    decoded: int = 0
    corrupt: int = 0


def _roles(rec: Recording) -> dict[str, str]:
    from logproc.io.decode import CAMERA_INFO_TYPES, IMAGE_TYPES, IMU_TYPES, POSE_TYPES, TF_TYPES

    groups = (
        ("camera", IMAGE_TYPES),
        ("camera_info", CAMERA_INFO_TYPES),
        ("imu", IMU_TYPES),
        ("poses", POSE_TYPES),
        ("tf", TF_TYPES),
    )
    out = {}
    for t in rec.topics():
        for role, types in groups:
            if t.msgtype in types:
                out[t.name] = role
    return out


def _check(rec: Recording, quiet: bool) -> dict[str, dict[str, Any]]:
    """Decode every message of every stream logproc reads (cameras, camera info, IMU, poses,
    TF) in one pass; MCAP chunk CRCs are checked by the reader. Per topic: role, messages,
    decoded, corrupt. Whatever streams there are (none, one or several cameras) are checked;
    an unknown image encoding, a camera topic with no decodable frame and (``--strict-stamps``)
    a bad stamp raise RecordingError."""
    from logproc.errors import GeometryError
    from logproc.io.decode import (
        CorruptMessageError,
        decode_camera,
        decode_imu,
        decode_poses,
        image_fast_path,
        make_decoder,
        split_image,
    )
    from logproc.io.images import ImageDecodeError, ImageTooLargeError, UnknownEncodingError
    from logproc.progress import Progress

    roles = _roles(rec)
    report = rec.report()
    det = rec.detected()
    stats = {t: _Stream(r) for t, r in roles.items()}
    stamps = {t: StampCheck(rec, t, r) for t, r in roles.items() if r in ("camera", "imu", "poses")}
    decoders: dict[int, Any] = {}
    intrinsics = rec.camera() if rec.options.calibration_file is not None else None
    ranged = rec.options.start_ns is not None or rec.options.end_ns is not None
    total = None if ranged else sum(t.count for t in rec.topics() if t.name in roles)

    def decoder(channel: Any) -> Any:
        if channel.id not in decoders:
            fast = roles[channel.topic] == "camera" and image_fast_path(channel)
            decoders[channel.id] = None if fast else make_decoder(channel, rec.path)
        return decoders[channel.id]

    with Progress("check", total=total, quiet=quiet, unit="messages") as progress:
        for msg in rec.raw_messages(sorted(roles)):
            progress.advance()
            topic, channel = msg.topic, msg.channel
            st, role = stats[topic], roles[topic]
            st.messages += 1
            try:
                if role == "camera":
                    stamp, _frame_id, pixels = split_image(
                        channel, msg.data, decoder(channel), max_pixels=rec.options.max_image_pixels
                    )
                    if not stamps[topic].keep(stamp):
                        continue
                    try:
                        image = pixels()
                    except UnknownEncodingError as err:
                        raise RecordingError(f"{topic}: {err}", path=rec.path) from err
                    except ImageTooLargeError as err:
                        raise RecordingError(
                            f"{topic}: the frame logged at {msg.log_time_ns} ns: {err}", path=rec.path,
                            hint="raise the limit with --max-image-pixels N",
                        ) from err
                    except ImageDecodeError:
                        st.corrupt += 1
                        report.corrupt_frames += 1
                        continue
                    if (
                        topic == det.camera
                        and intrinsics is not None
                        and (intrinsics.width, intrinsics.height) != image.shape[1::-1]
                    ):
                        report.frame_size_mismatch += 1
                elif role == "camera_info":
                    cam = decode_camera(channel, msg.data, decoder(channel))
                    if topic == det.camera_info and rec.options.calibration_file is None:
                        intrinsics = cam or intrinsics
                elif role == "imu":
                    sample = decode_imu(channel, msg.data, decoder(channel), msg.log_time_ns)
                    if not stamps[topic].keep(sample.stamp_ns):
                        continue
                else:
                    samples = decode_poses(channel, msg.data, decoder(channel), msg.log_time_ns)
                    if role == "poses" and samples and not stamps[topic].keep(samples[0].stamp_ns):
                        continue
            except (CorruptMessageError, GeometryError, AttributeError):
                st.corrupt += 1
                if role == "camera":
                    report.corrupt_frames += 1
                else:
                    report.corrupt_messages += 1
                continue
            st.decoded += 1
    for topic, st in stats.items():
        if st.role != "camera" or st.decoded:
            continue
        if st.corrupt:
            raise RecordingError(f"{topic}: all {st.corrupt} frames are corrupt", path=rec.path)
        if topic == det.camera:
            read = rec.report()
            if read.has_losses():
                why = "; ".join(read.warnings()[:3])
                raise RecordingError(f"{topic}: no frame could be read ({why})", path=rec.path)
            where = " in the selected time range" if ranged else ""
            raise RecordingError(f"{topic}: no frames{where}", path=rec.path)
    return {t: dataclasses.asdict(st) for t, st in stats.items()}


def _rate(value: float | None) -> str:
    return f"{value:8.2f} Hz" if value is not None else "        -   "


def _print_text(s: dict[str, Any]) -> None:
    p = print
    container = {"mcap": "MCAP", "bag1": "ROS 1 bag", "bag2": "ROS 2 bag"}[s["container"]]
    if "profile" in s:
        container += f" (profile {s['profile'] or '-'}, library {s['library'] or '-'})"
    p(f"path:      {s['path']}")
    p(f"container: {container}")
    p(f"messages:  {s['messages']}")
    p(f"duration:  {s['duration_s']:.3f} s")
    if s["start_ns"] is not None:
        p(f"start:     {sec_text_from_ns(s['start_ns'])} s (log_time)")
        p(f"end:       {sec_text_from_ns(s['end_ns'])} s")
    p("topics:")
    width = max((len(t["name"]) for t in s["topics"]), default=5)
    twidth = max((len(t["msgtype"]) for t in s["topics"]), default=5)
    for t in s["topics"]:
        p(
            f"  {t['name']:<{width}}  {t['msgtype']:<{twidth}}  {t['encoding']:<8} "
            f"{t['count']:>8} msgs {_rate(t['rate_hz'])}"
        )
    d = s["detected"]

    def one(value: str | None, candidates: list[str]) -> str:
        if value:
            return value
        return f"ambiguous: {', '.join(candidates)}" if len(candidates) > 1 else "-"

    cam = one(d["camera"], d["camera_candidates"])
    if d["camera"]:
        cam += f" ({d['camera_encoding']})"
    p("detected:")
    p(f"  camera:      {cam}")
    p(f"  camera info: {one(d['camera_info'], d['camera_info_candidates'])}")
    imu = one(d["imu"], d["imu_candidates"])
    if d.get("imu_accel"):
        imu += f" + {d['imu_accel']} (gyro + accelerometer, merged)"
    p(f"  imu:         {imu}")
    p(f"  poses:       {', '.join(d['poses']) or '-'}")
    p(f"  tf:          {', '.join(d['tf']) or '-'}")
    f = s.get("frames") or {}
    if f.get("camera"):
        extra = ""
        if f.get("imu"):
            extra = f", imu {f['imu']} (rotation to the camera {f['imu_rotation_deg']:.3g} deg)"
        p(f"frames:      camera {f['camera']}{extra}")
    k = s["intrinsics"]
    if k:
        dist = (
            ""
            if k["distortion_model"] == "none"
            else " " + " ".join(f"{v:.6g}" for v in k["distortion"])
        )
        p(
            f"intrinsics:  {k['width']}x{k['height']} fx={k['fx']:.6g} fy={k['fy']:.6g} "
            f"cx={k['cx']:.6g} cy={k['cy']:.6g} {k['distortion_model']}{dist}  (from {k['source']})"
        )
    else:
        p(f"intrinsics:  none ({s['intrinsics_problem']})")
    if "check" in s:
        p("checked:")
        cwidth = max((len(t) for t in s["check"]), default=5)
        for topic, c in s["check"].items():
            bad = f", {c['corrupt']} corrupt" if c["corrupt"] else ""
            p(f"  {topic:<{cwidth}}  {c['role']:<11} {c['decoded']}/{c['messages']} decoded{bad}")
        if s["decoded_frames"] is not None:
            p(f"decoded:     {s['decoded_frames']} frames")
    if s["metadata"]:
        p(f"metadata:    {', '.join(s['metadata'])}")


def run(args: argparse.Namespace) -> int:
    args.validate_crcs = args.check
    with open_from_args(args.recording, args) as rec:
        summary = _summary(rec, args.check, args.quiet)
    if args.json is not None:
        emit_json(args.json, json.dumps(summary, indent=2) + "\n")
    if not to_stdout(args.json):
        _print_text(summary)
    for line in summary["warnings"]:
        print(f"logproc: warning: {summary['path']}: {line}", file=sys.stderr)
    return 0
