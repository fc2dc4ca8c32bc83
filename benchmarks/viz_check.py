"""Rendered check that a recording's trajectory lies on its map, from the .rrd itself.

Builds (or takes) an .rrd of a benchmark case, reads it back with Rerun's API, and from the
same data that was logged renders a top-down PNG (map points, map camera path, ground truth,
trajectory coloured by status, failed frames) and prints figures:

- ``sees_map``: share of the logged camera poses that see >= 50 map points (in front of the
  camera, inside the image, with the logged pinhole) and ``visible_points_median``: the
  check for any scene (orbits of an object as well as surveys of a floor);
- ``dist_to_map_camera_median_m``: 3-D distance to the nearest map camera;
- ``on_map``: fraction of trajectory positions whose distance to the nearest map point
  (points; the map cameras when the map has no points), measured in the ground plane
  (perpendicular to the recording's up axis), is within the case's loose threshold 0.15·D;
- ``inside_hull``: fraction inside the 2-D convex hull of that reference;
- ``horiz_dist_median`` / ``_p95`` (m) and ``height_above_points_median`` (m) next to the
  map cameras' own median height above the points.

Usage::

    # after `logproc map` + `logproc localize` (the real check):
    python benchmarks/viz_check.py --case pool_survey --results OUT.mcap --map MAP_DIR
    # an existing .rrd:
    python benchmarks/viz_check.py --case pool_survey --rrd run.rrd
    # before map/localize exist: GT stands in for the estimate (checks the viz chain only):
    python benchmarks/viz_check.py --case pool_survey --dry-run

Reads ../shared/bench (``--bench-dir`` or ``LOGPROC_BENCH_DIR``). Writes
``benchmarks/results/viz_check_<case>.png`` + ``.json`` (the figures) and ``viz_<case>.rrd``
(not committed: large).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from logproc.geometry import Pose, ns_from_sec
from logproc.records import LocalizationResult, LocalizationStatus, PoseSample
from logproc.viz import entities as ent
from logproc.viz.readback import RrdSummary, read_rrd

HERE = Path(__file__).resolve().parent
DEFAULT_BENCH = HERE.parent.parent / "shared" / "bench"


def _read_tum(path: Path) -> list[PoseSample]:
    """ADAPTER until logproc.io.pose_files lands: ``t tx ty tz qx qy qz qw`` lines."""
    out = []
    for line in path.read_text().splitlines():
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        values = [float(v) for v in fields[1:8]]
        stamp = ns_from_sec(fields[0])
        out.append(
            PoseSample(stamp, stamp, "map", "camera", Pose.from_quat_xyzw(values[3:7], values[:3]))
        )
    return out


def _up_axis(summary: RrdSummary) -> str:
    """The up axis the recording's ``world`` ViewCoordinates say (``+z`` when none)."""
    import rerun as rr

    rows = summary.values(ent.WORLD, "ViewCoordinates:xyz")
    for up, name in ent.UP_VIEW_COORDINATES.items():
        if rows and rows[-1] == getattr(rr.ViewCoordinates, name).as_arrow_array().to_pylist():
            return up
    return "+z"


def _plane_axes(up: str) -> tuple[int, int, int, float]:
    """(horizontal axis a, horizontal axis b, up axis index, up sign)."""
    k = "xyz".index(up[1])
    a, b = [i for i in range(3) if i != k]
    return a, b, k, 1.0 if up[0] == "+" else -1.0


def build_dry_run_rrd(
    case_dir: Path, case: dict[str, Any], rrd: Path, image_every: int
) -> dict[str, float]:
    """GT as the estimate, map GT as the map cameras, the query recording's images and IMU
    (when logproc.io can read it): checks logging, read-back and render on real data."""
    import time

    from logproc.viz.log import RerunLogger

    map_gt = _read_tum(case_dir / "map_gt.tum")
    query_gt = _read_tum(case_dir / "query_gt.tum")
    results = [
        LocalizationResult(
            i, s.stamp_ns, s.log_time_ns, LocalizationStatus.ANCHOR, 0, 0, "gt", s.parent_from_child
        )
        for i, s in enumerate(query_gt)
    ]
    by_stamp = {r.stamp_ns: r for r in results}
    timings: dict[str, float] = {}
    with RerunLogger(
        rrd_path=rrd,
        image_every=image_every,
        recording_name=f"{case_dir.name} (dry run: GT as estimate)",
    ) as lg:
        lg.log_map(
            np.zeros((0, 3)),
            None,
            [s.parent_from_child for s in map_gt],
            [s.stamp_ns for s in map_gt],
        )
        frames: list[Any] = []
        imu: list[Any] = []
        try:
            from logproc.io import open_recording

            recording = open_recording(case_dir / case["files"]["query"])
            frames = list(recording.frames())
            imu = list(recording.imu())
        except ImportError:
            print("logproc.io.open_recording not available: no images / IMU in the dry run")
        shown = set()
        t = time.perf_counter()
        for frame in frames:
            result = by_stamp.get(frame.stamp_ns)
            if result is not None:
                lg.log_frame(frame, result)
                shown.add(result.frame_index)
        timings["log_frame_ms_per_frame"] = 1e3 * (time.perf_counter() - t) / max(1, len(shown))
        for r in results:
            if r.frame_index not in shown:
                lg.log_result(r)
        t = time.perf_counter()
        lg.log_imu(imu)
        timings["log_imu_ms_total"] = 1e3 * (time.perf_counter() - t)
        lg.log_trajectory(results)
        lg.log_stats(results)
        lg.log_ground_truth(query_gt)
    timings["frames_with_image"] = float(len(shown))
    timings["imu_samples"] = float(len(imu))
    return timings


def build_rrd(
    case_dir: Path, case: dict[str, Any], results: Path, map_dir: Path, rrd: Path
) -> None:
    from logproc.viz.from_files import build_recording
    from logproc.viz.log import RerunLogger

    query = case_dir / case["files"]["query"]
    with RerunLogger(rrd_path=rrd, recording_name=f"{case_dir.name}") as lg:
        has_imu = any("Imu" in t for t in case.get("topics_query", {}).values())
        counts = build_recording(
            lg,
            results,
            map_dir=map_dir,
            gt_path=case_dir / "query_gt.tum",
            imu_from=query if has_imu else None,
            images_from=query,
            quiet=True,
        )
    print(f"logged: {counts}")


def _sees_map(
    summary: RrdSummary, pts: np.ndarray, min_points: int = 50, shift: np.ndarray | None = None
) -> dict[str, float]:
    """How many map points each logged camera pose sees (in front, inside the image).

    Poses: the ``world/mission/camera`` transforms (world_from_cam, quaternion xyzw);
    intrinsics: the last logged pinhole (column-major K, Rerun pixel space, and resolution).
    A trajectory that lies on the map looks at it: ``sees_map`` is the share of poses that see
    at least ``min_points`` points. ``shift`` (3,) moves every pose first: a negative control.
    """
    quats = summary.array(ent.CAMERA, "Transform3D:quaternion").reshape(-1, 4)
    trans = summary.array(ent.CAMERA, "Transform3D:translation").reshape(-1, 3)
    ks = summary.values(ent.IMAGE, "Pinhole:image_from_camera")
    res = summary.values(ent.IMAGE, "Pinhole:resolution")
    if not len(quats) or not ks or not res:
        return {}
    K = np.asarray(ks[-1], dtype=float).reshape(3, 3).T
    width, height = np.asarray(res[-1], dtype=float).reshape(2)
    counts = []
    for q, t in zip(quats, trans, strict=True):
        cam_from_world = Pose.from_quat_xyzw(q, t + (0.0 if shift is None else shift)).inverse()
        xyz = cam_from_world.transform(pts)
        front = xyz[:, 2] > 1e-6
        uvw = xyz[front] @ K.T
        uv = uvw[:, :2] / uvw[:, 2:3]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
        counts.append(int(inside.sum()))
    return {
        "sees_map": float(np.mean(np.asarray(counts) >= min_points)),
        "visible_points_median": float(np.median(counts)),
    }


def check(summary: RrdSummary, scale_d: float, png: Path, title: str) -> dict[str, float]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.spatial import Delaunay, cKDTree

    up = _up_axis(summary)
    a, b, k, sign = _plane_axes(up)
    pts = summary.array(ent.MAP_POINTS, "Points3D:positions").reshape(-1, 3)
    cams = summary.array(ent.MAP_CAMERAS, "Points3D:positions").reshape(-1, 3)
    traj = summary.array(ent.TRAJECTORY_POINTS, "Points3D:positions").reshape(-1, 3)
    classes = np.asarray(summary.values(ent.TRAJECTORY_POINTS, "Points3D:class_ids")[-1:] or [[]])
    classes = classes.reshape(-1)
    failed = summary.array(ent.TRAJECTORY_FAILED, "Points3D:positions").reshape(-1, 3)
    gt = summary.array(ent.GT_POINTS, "Points3D:positions").reshape(-1, 3)
    ref = pts if len(pts) else cams
    figures: dict[str, float] = {
        "map_points": float(len(pts)),
        "map_cameras": float(len(cams)),
        "trajectory_points": float(len(traj)),
        "failed_markers": float(len(failed)),
        "gt_points": float(len(gt)),
        "loose_threshold_m": 0.15 * scale_d,
    }
    if len(traj) and len(ref) >= 3:
        dist, _ = cKDTree(ref[:, [a, b]]).query(traj[:, [a, b]])
        figures["on_map"] = float(np.mean(dist <= 0.15 * scale_d))
        figures["horiz_dist_median_m"] = float(np.median(dist))
        figures["horiz_dist_p95_m"] = float(np.percentile(dist, 95))
        try:
            hull = Delaunay(ref[:, [a, b]])
            figures["inside_hull"] = float(np.mean(hull.find_simplex(traj[:, [a, b]]) >= 0))
        except Exception:  # degenerate reference (collinear cameras)
            figures["inside_hull"] = float("nan")
        if len(cams):
            d3, _ = cKDTree(cams).query(traj)
            figures["dist_to_map_camera_median_m"] = float(np.median(d3))
        if len(pts):
            figures.update(_sees_map(summary, pts))
            shift = np.zeros(3)
            shift[a] = 5.0 * scale_d  # sideways by 5 scene scales: the map leaves the view
            control = _sees_map(summary, pts, shift=shift)
            if control:
                figures["sees_map_control_shifted_5D"] = control["sees_map"]
            ground = float(np.median(sign * pts[:, k]))
            figures["height_above_points_median_m"] = float(np.median(sign * traj[:, k]) - ground)
            if len(cams):
                figures["map_camera_height_median_m"] = float(np.median(sign * cams[:, k]) - ground)

    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    if len(pts):
        rgb = summary.array(ent.MAP_POINTS, "Points3D:colors").astype(np.uint32).reshape(-1)
        colors = np.stack([(rgb >> 24) & 255, (rgb >> 16) & 255, (rgb >> 8) & 255], axis=1) / 255.0
        ax.scatter(pts[:, a], pts[:, b], s=1, c=colors, label=f"map points ({len(pts)})")
    if len(cams):
        ax.plot(cams[:, a], cams[:, b], "-", color="0.6", lw=1, label=f"map cameras ({len(cams)})")
    if len(gt):
        ax.plot(gt[:, a], gt[:, b], "-", color="magenta", lw=1, label="ground truth")
    for status in LocalizationStatus:
        sel = classes == status.code if len(classes) == len(traj) else np.zeros(len(traj), bool)
        if sel.any():
            color = np.array(ent.STATUS_COLORS[status]) / 255.0
            ax.scatter(
                traj[sel, a], traj[sel, b], s=14, color=color, label=f"{status.value} ({sel.sum()})"
            )
    if len(failed):
        ax.scatter(
            failed[:, a],
            failed[:, b],
            marker="x",
            s=30,
            color="red",
            label=f"failed ({len(failed)})",
        )
    ax.set_xlabel(f"{'xyz'[a]} (m)")
    ax.set_ylabel(f"{'xyz'[b]} (m)")
    ax.set_aspect("equal")
    ax.set_title(f"{title}: top-down (up = {up})")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", required=True)
    parser.add_argument(
        "--bench-dir", default=os.environ.get("LOGPROC_BENCH_DIR", str(DEFAULT_BENCH))
    )
    parser.add_argument("--rrd", help="check this .rrd instead of building one")
    parser.add_argument("--results", help="output MCAP of `logproc localize` for the case")
    parser.add_argument("--map", dest="map_dir", help="map directory of the case")
    parser.add_argument("--dry-run", action="store_true", help="GT as the estimate (no map points)")
    parser.add_argument("--image-every", type=int, default=1, help="image decimation (dry run)")
    parser.add_argument("--out-dir", default=str(HERE / "results"))
    args = parser.parse_args(argv)

    bench = Path(args.bench_dir)
    case = json.loads((bench / "manifest.json").read_text())["cases"][args.case]
    case_dir = bench / args.case
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    logged: dict[str, float] = {}
    if args.rrd:
        rrd, title = Path(args.rrd), f"{args.case} ({Path(args.rrd).name})"
    elif args.results and args.map_dir:
        rrd, title = out / f"viz_{args.case}.rrd", f"{args.case}: localize"
        build_rrd(case_dir, case, Path(args.results), Path(args.map_dir), rrd)
    elif args.dry_run:
        rrd, title = out / f"viz_{args.case}_dry.rrd", f"{args.case}: dry run (GT as estimate)"
        logged = build_dry_run_rrd(case_dir, case, rrd, args.image_every)
    else:
        parser.error("give --rrd FILE, --results OUT.mcap --map MAP_DIR, or --dry-run")
    summary = read_rrd(rrd)
    suffix = "_dry" if args.dry_run and not args.rrd else ""
    png = out / f"viz_check_{args.case}{suffix}.png"
    figures = {**logged, **check(summary, float(case["scene_scale"]["D"]), png, title)}
    print(f"rrd: {rrd} ({rrd.stat().st_size / 1e6:.2f} MB), png: {png}")
    print(f"timelines: {summary.timeline_ranges}")
    for key, value in figures.items():
        print(f"{key}: {value:.4g}")
    report = {"case": args.case, "rrd": rrd.name, "png": png.name, "argv": sys.argv[1:], **figures}
    png.with_suffix(".json").write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
