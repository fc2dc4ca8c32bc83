"""Read speed and memory of logproc's recording reader on a JPEG MCAP.

Speed: decoded frames/s through ``open_recording(...).frames()`` against plain ``mcap``
iteration + ``cv2.imdecode`` of the same file, in the same process, interleaved rounds (the
machine is shared: the median of the per-round ratios is the figure). The plain loop takes the
JPEG out of the cdr CompressedImage by its start-of-image marker, the cheapest it can be.
Target: ratio >= 0.9.

Memory: peak RSS of a fresh process that reads every frame of a recording with N frames and of
one with 10 N (the bench frames repeated, new times), each for logproc and for plain mcap.
Target: flat (logproc's 10N / N peak ratio close to 1).

    python benchmarks/io_read_speed.py [--bench-dir DIR] [--case pool_survey] [--rounds 5]

Reads ../shared/bench (``--bench-dir`` or ``LOGPROC_BENCH_DIR``); writes temp recordings into
a temp folder; results to ``benchmarks/results/io_read_speed.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_BENCH = ROOT.parent / "shared" / "bench"
TOPIC = "/camera/image/compressed"


def plain_mcap(path: Path, topic: str) -> int:
    """Frames decoded by plain mcap iteration + cv2.imdecode (the reference loop)."""
    import cv2
    import numpy as np
    from mcap.reader import make_reader

    n = 0
    with path.open("rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=[topic]):
            data = message.data
            start = data.find(b"\xff\xd8\xff")
            img = cv2.imdecode(np.frombuffer(data, np.uint8, offset=start), cv2.IMREAD_COLOR)
            if img is not None:
                n += 1
    return n


def via_logproc(path: Path, topic: str) -> int:
    from logproc.io import open_recording

    n = 0
    with open_recording(path, camera_topic=topic) as rec:
        for _frame in rec.frames():
            n += 1
    return n


LOOPS = {"plain_mcap": plain_mcap, "logproc": via_logproc}


def worker(kind: str, path: Path, topic: str) -> None:
    """Child process: read every frame, print frames, seconds and peak RSS (KiB)."""
    import cv2

    cv2.setNumThreads(1)
    # Import everything first so the peak reflects reading, not import sizes alone.
    import logproc.io  # noqa: F401

    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t, c = time.perf_counter(), time.process_time()
    n = LOOPS[kind](path, topic)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # A second pass under tracemalloc: the peak of what reading allocates (numpy/OpenCV
    # buffers included), which RSS hides below the import-time peak.
    tracemalloc.start()
    LOOPS[kind](path, topic)
    traced_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(
        json.dumps(
            {
                "frames": n,
                "seconds": dt,
                "cpu_seconds": dc,
                "maxrss_kib": rss,
                "maxrss_before_kib": rss_before,
                "traced_peak_bytes": traced_peak,
            }
        )
    )


def grown_copy(src: Path, dst: Path, factor: int, topic: str) -> int:
    """``dst``: ``src``'s JPEG frames and camera info repeated ``factor`` times with new times."""
    from logproc.io import RecordingWriter, open_recording

    with open_recording(src, camera_topic=topic) as rec:
        camera = rec.camera()
        payloads = []
        for msg in rec.raw_messages([topic]):
            data = msg.data
            payloads.append(data[data.find(b"\xff\xd8\xff") :])
    dt = 100_000_000
    t0 = 1_700_000_000_000_000_000
    with RecordingWriter(dst, "mcap-ros2") as w:
        k = 0
        for _ in range(factor):
            for jpeg in payloads:
                t = t0 + k * dt
                w.write_camera_info("/camera/camera_info", t, t, camera, "camera")
                w.write_compressed_image(topic, t, t, jpeg, "jpeg", "camera")
                k += 1
    return k


def run_child(kind: str, path: Path, topic: str) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--worker", kind, str(path), "--topic", topic],
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--bench-dir", type=Path, default=Path(os.environ.get("LOGPROC_BENCH_DIR", DEFAULT_BENCH))
    )
    parser.add_argument("--case", default="pool_survey")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument(
        "--grow", type=int, default=10, help="the large recording is GROW x the small one"
    )
    parser.add_argument("--topic", default=TOPIC)
    parser.add_argument(
        "--large-rounds", type=int, default=3, help="speed rounds on the large file"
    )
    parser.add_argument("--worker", nargs=2, metavar=("KIND", "PATH"), help=argparse.SUPPRESS)
    parser.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "io_read_speed.json"
    )
    args = parser.parse_args()
    if args.worker:
        worker(args.worker[0], Path(args.worker[1]), args.topic)
        return 0

    import cv2

    cv2.setNumThreads(1)  # both loops single-threaded: the comparison is of the loops
    src = args.bench_dir / args.case / "map.mcap"
    if not src.is_file():
        raise SystemExit(f"{src}: not found (give --bench-dir or LOGPROC_BENCH_DIR)")
    result: dict[str, object] = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "input": str(src),
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
        "opencv": cv2.__version__,
    }
    # -- speed, interleaved in one process; CPU time of this process (the machine is shared,
    # wall time is reported too). Round 0 is a warm-up (imports, schema parsing, codegen).
    rates: dict[str, list[float]] = {k: [] for k in LOOPS}
    wall: dict[str, list[float]] = {k: [] for k in LOOPS}
    ratios, wall_ratios = [], []
    first_round: dict[str, float] = {}
    frames = 0
    for r in range(args.rounds + 1):
        round_rates, round_wall = {}, {}
        for kind, loop in LOOPS.items():
            t, c = time.perf_counter(), time.process_time()
            frames = loop(src, args.topic)
            round_rates[kind] = frames / (time.process_time() - c)
            round_wall[kind] = frames / (time.perf_counter() - t)
        if r == 0:
            first_round = {"ratio_cpu": round_rates["logproc"] / round_rates["plain_mcap"]}
            continue
        for kind in LOOPS:
            rates[kind].append(round_rates[kind])
            wall[kind].append(round_wall[kind])
        ratios.append(round_rates["logproc"] / round_rates["plain_mcap"])
        wall_ratios.append(round_wall["logproc"] / round_wall["plain_mcap"])
    speed = {
        "frames": frames,
        "plain_mcap_fps_cpu_median": statistics.median(rates["plain_mcap"]),
        "logproc_fps_cpu_median": statistics.median(rates["logproc"]),
        "ratio_cpu_median": statistics.median(ratios),
        "ratio_cpu_per_round": ratios,
        "ratio_wall_median": statistics.median(wall_ratios),
        "ratio_wall_per_round": wall_ratios,
        "warmup_round": first_round,
        "target_ratio": 0.9,
    }
    result["speed"] = speed
    print(
        f"speed ({frames} frames, {args.rounds} rounds + warm-up, CPU time): plain mcap "
        f"{speed['plain_mcap_fps_cpu_median']:.1f} fps, logproc {speed['logproc_fps_cpu_median']:.1f} fps, "
        f"ratio {speed['ratio_cpu_median']:.3f} (per round {', '.join(f'{r:.3f}' for r in ratios)}; "
        f"wall-time ratio {speed['ratio_wall_median']:.3f}; warm-up round {first_round['ratio_cpu']:.3f}; "
        "target >= 0.9)"
    )
    # -- memory: N and GROW x N frames, fresh processes ----------------------------------
    with tempfile.TemporaryDirectory() as tmp:
        small, large = Path(tmp) / "small.mcap", Path(tmp) / "large.mcap"
        n_small = grown_copy(src, small, 1, args.topic)
        n_large = grown_copy(src, large, args.grow, args.topic)
        bytes_small, bytes_large = small.stat().st_size, large.stat().st_size
        memory: dict[str, object] = {
            "frames_small": n_small,
            "frames_large": n_large,
            "bytes_small": bytes_small,
            "bytes_large": bytes_large,
        }
        for kind in LOOPS:
            a = run_child(kind, small, args.topic)
            b = run_child(kind, large, args.topic)
            memory[kind] = {
                "maxrss_small_mib": a["maxrss_kib"] / 1024,
                "maxrss_large_mib": b["maxrss_kib"] / 1024,
                "large_over_small": b["maxrss_kib"] / a["maxrss_kib"],
                "traced_peak_small_mib": a["traced_peak_bytes"] / 2**20,
                "traced_peak_large_mib": b["traced_peak_bytes"] / 2**20,
                "traced_large_over_small": b["traced_peak_bytes"] / a["traced_peak_bytes"],
                "fps_cpu_small": a["frames"] / a["cpu_seconds"],
                "fps_cpu_large": b["frames"] / b["cpu_seconds"],
            }
            m = memory[kind]
            assert isinstance(m, dict)
            print(
                f"memory {kind}: peak RSS {m['maxrss_small_mib']:.1f} MiB ({n_small} frames, "
                f"{bytes_small / 2**20:.1f} MiB file) -> {m['maxrss_large_mib']:.1f} MiB "
                f"({n_large} frames, {bytes_large / 2**20:.1f} MiB file): x{m['large_over_small']:.3f}; "
                f"traced peak {m['traced_peak_small_mib']:.2f} -> {m['traced_peak_large_mib']:.2f} MiB "
                f"(x{m['traced_large_over_small']:.3f}); {m['fps_cpu_small']:.0f} -> {m['fps_cpu_large']:.0f} fps (CPU)"
            )
        result["memory"] = memory
        # Speed on the large file too (one-off costs amortized), interleaved, CPU time.
        large_ratios = []
        for _ in range(args.large_rounds):
            fps = {}
            for kind, loop in LOOPS.items():
                c = time.process_time()
                n = loop(large, args.topic)
                fps[kind] = n / (time.process_time() - c)
            large_ratios.append(fps["logproc"] / fps["plain_mcap"])
        result["speed_large"] = {
            "frames": n_large,
            "ratio_cpu_median": statistics.median(large_ratios),
            "ratio_cpu_per_round": large_ratios,
        }
        print(
            f"speed on the {n_large}-frame recording (CPU time): ratio "
            f"{statistics.median(large_ratios):.3f} (per round {', '.join(f'{r:.3f}' for r in large_ratios)})"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_name(args.out.name + ".tmp")
    tmp_out.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp_out, args.out)
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
