"""``logproc info`` on every shared recording, checked against the manifest / SOURCE.md counts.

For each bench case: the MAP/QUERY recordings' topics and types against ``manifest.json``
(``topics_map`` / ``topics_query``) and the image counts against ``n_map`` / ``n_query``
(``n_images`` for euroc_imu); the images must also decode (``info --check``). The real
recordings under ``../shared/data/recordings`` are checked against the counts of its SOURCE.md.

    python benchmarks/io_info_check.py [--bench-dir DIR]

Results to ``benchmarks/results/io_info_check.json``; exit 1 when something differs.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

from logproc.cli import main as logproc_main

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BENCH = ROOT.parent / "shared" / "bench"

#: Counts per topic from ../shared/data/recordings/SOURCE.md.
DATA_RECORDINGS: dict[str, dict[str, tuple[str, int]]] = {
    "ros1/t265_trimmed_locoffice.bag": {
        "/camera/fisheye1/image_raw": ("sensor_msgs/msg/Image", 3),
        "/camera/fisheye2/image_raw": ("sensor_msgs/msg/Image", 3),
        "/camera/gyro/sample": ("sensor_msgs/msg/Imu", 19),
        "/camera/accel/sample": ("sensor_msgs/msg/Imu", 6),
        "/camera/odom/sample": ("nav_msgs/msg/Odometry", 19),
    },
    "ros1/ROS_example.bag": {
        "groundtruth": ("geometry_msgs/msg/PoseStamped", 12765),
        "ORB-SLAM": ("geometry_msgs/msg/PoseStamped", 8362),
        "S-PTAM": ("geometry_msgs/msg/PoseStamped", 5439),
    },
    "ros1/tf_example.bag": {
        "/tf": ("tf2_msgs/msg/TFMessage", 517),
        "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
    },
    "ros2_sqlite/tf_example": {
        "/tf": ("tf2_msgs/msg/TFMessage", 517),
        "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
    },
    "mcap/nav2_turtlebot.mcap": {
        "/odom": ("nav_msgs/msg/Odometry", 2639),
        "/tf": ("tf2_msgs/msg/TFMessage", 5422),
        "/tf_static": ("tf2_msgs/msg/TFMessage", 1),
        "/amcl_pose": ("geometry_msgs/msg/PoseWithCovarianceStamped", 135),
    },
}


def _normalize(msgtype: str) -> str:
    name = msgtype.split(" ")[0]
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def info_json(path: Path, check: bool) -> tuple[int, dict[str, Any] | None, str]:
    out, err = io.StringIO(), io.StringIO()
    argv = ["info", str(path), "--json", "-q"] + (["--check"] if check else [])
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = logproc_main(argv)
    return rc, (json.loads(out.getvalue()) if rc == 0 else None), err.getvalue().strip()


def compare(info: dict[str, Any], expected: dict[str, tuple[str, int | None]]) -> list[str]:
    got = {t["name"]: (t["msgtype"], t["count"]) for t in info["topics"]}
    problems = []
    for topic, (msgtype, count) in expected.items():
        if topic not in got:
            problems.append(f"{topic}: missing")
            continue
        if got[topic][0] != msgtype:
            problems.append(f"{topic}: type {got[topic][0]} != {msgtype}")
        if count is not None and got[topic][1] != count:
            problems.append(f"{topic}: {got[topic][1]} messages != {count}")
    extra = sorted(set(got) - set(expected))
    if extra:
        problems.append(f"topics not in the manifest: {', '.join(extra)}")
    return problems


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--bench-dir", type=Path, default=Path(os.environ.get("LOGPROC_BENCH_DIR", DEFAULT_BENCH))
    )
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "io_info_check.json"
    )
    args = parser.parse_args()
    manifest = json.loads((args.bench_dir / "manifest.json").read_text())
    rows: list[dict[str, Any]] = []
    for case, c in sorted(manifest["cases"].items()):
        files = c["files"]
        parts = (
            [("recording", "recording", c.get("topics", {}), c.get("n_images"))]
            if "recording" in files
            else [
                ("map", files["map"], c.get("topics_map", {}), c.get("n_map")),
                ("query", files["query"], c.get("topics_query", {}), c.get("n_query")),
            ]
        )
        for split, name, topics, n_images in parts:
            path = args.bench_dir / case / name.split(" ")[0]
            rc, info, err = info_json(path, check=True)
            row: dict[str, Any] = {"case": case, "split": split, "path": str(path), "rc": rc}
            if info is None:
                row["problems"] = [err]
            else:
                image_topics = [t for t, m in topics.items() if "Image" in m]
                expected = {
                    t: (_normalize(m), n_images if t in image_topics else None)
                    for t, m in topics.items()
                }
                row["problems"] = compare(info, expected)
                if info.get("decoded_frames") != n_images:
                    row["problems"].append(
                        f"decoded {info.get('decoded_frames')} frames != {n_images}"
                    )
                row["counts"] = {t["name"]: t["count"] for t in info["topics"]}
                row["detected"] = {
                    k: info["detected"][k] for k in ("camera", "camera_info", "imu", "poses", "tf")
                }
                row["intrinsics"] = info["intrinsics"]
                row["decoded_frames"] = info.get("decoded_frames")
                row["warnings"] = info["warnings"]
            rows.append(row)
    data_dir = args.bench_dir.parent / "data" / "recordings"
    for rel, expected_counts in DATA_RECORDINGS.items():
        path = data_dir / rel
        rc, info, err = info_json(path, check=False)
        row = {"case": "data/recordings", "split": rel, "path": str(path), "rc": rc}
        if info is None:
            row["problems"] = [err]
        else:
            row["problems"] = compare(info, {k: (t, n) for k, (t, n) in expected_counts.items()})
            row["counts"] = {t["name"]: t["count"] for t in info["topics"]}
            row["detected"] = {
                k: info["detected"][k] for k in ("camera", "camera_info", "imu", "poses", "tf")
            }
        rows.append(row)
    bad = 0
    for row in rows:
        status = "ok" if not row["problems"] else "DIFFERS: " + "; ".join(row["problems"])
        bad += bool(row["problems"])
        counts = ", ".join(f"{k} {v}" for k, v in sorted(row.get("counts", {}).items()))
        print(f"{row['case']:>16} {row['split']:<34} {status}\n{'':>17} {counts}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(
        json.dumps({"command": " ".join(["python", *sys.argv]), "rows": rows}, indent=2) + "\n"
    )
    os.replace(tmp, args.out)
    print(f"{len(rows) - bad}/{len(rows)} recordings match; -> {args.out}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
