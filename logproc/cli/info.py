"""``logproc info REC``: topics, types, counts, rates, duration, detected streams, intrinsics."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from logproc.errors import RecordingError
from logproc.geometry import sec_text_from_ns
from logproc.io.options import add_recording_options, open_from_args
from logproc.io.recording import Recording

HELP = "show topics, counts, rates and detected streams of a recording"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", help="an .mcap / ROS 1 .bag file or a ROS 2 bag folder")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument(
        "--check",
        action="store_true",
        help="decode every frame and check MCAP chunk CRCs: count corrupt frames, lost messages "
        "and bad stamps",
    )
    add_recording_options(parser, decimation=False)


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
        "poses": det.poses,
        "tf": det.tf,
    }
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
    if check:  # decodes every frame; an ambiguous or missing camera topic is an error here
        from logproc.progress import Progress

        n = 0
        with Progress("check", total=None, quiet=quiet) as progress:
            for _frame in rec.frames():
                n += 1
                progress.advance()
        out["decoded_frames"] = n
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
    p(f"  imu:         {one(d['imu'], d['imu_candidates'])}")
    p(f"  poses:       {', '.join(d['poses']) or '-'}")
    p(f"  tf:          {', '.join(d['tf']) or '-'}")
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
    if "decoded_frames" in s:
        p(f"decoded:     {s['decoded_frames']} frames")
    if s["metadata"]:
        p(f"metadata:    {', '.join(s['metadata'])}")


def run(args: argparse.Namespace) -> int:
    args.validate_crcs = args.check
    with open_from_args(args.recording, args) as rec:
        summary = _summary(rec, args.check, args.quiet)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_text(summary)
    for line in summary["warnings"]:
        print(f"logproc: warning: {summary['path']}: {line}", file=sys.stderr)
    return 0
