"""Speed: per-stage seconds per mission frame of configurations on every bench case, quiet and
with the CPU shared, beside a plain per-frame localizer, in one run.

    python benchmarks/speed.py [--configs default,full] [--cases a,b] [--load 2] [--work-dir DIR]

For each configuration (and ``plain``: XFeat + LighterGlue against the top-k retrieved map
frames, PnP, nothing else, ``benchmarks/recipes/plain.toml``: what a user assembles with hloc)
it runs ``logproc bench`` on the cases, first on a quiet machine, then (``--load N``) beside N
CPU-bound processes that keep N cores busy, and prints:

* per case and pooled: s/frame of each localization stage and their total (map loading to
  the output written; map building apart, per map frame), frames/s, recall;
* loaded / quiet throughput of each configuration;
* each configuration's throughput against ``plain``'s, quiet.

Maps are built once per configuration (the bench reuses them) and the timed runs start from
no mission cache: they time localization from the map loaded to the output written. Results
go to ``benchmarks/results/speed.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
RECIPES = REPO / "benchmarks" / "recipes"
LOCALIZE_STAGES = ("load_map", "enhance", "features", "imu", "tracking", "retrieval", "global_match", "densify", "plane", "temporal",
                   "refine", "write")


def _burn(stop: Any) -> None:
    x = 1.0
    while not stop.is_set():
        for _ in range(100_000):
            x = x * 1.0000001 + 1e-9


def _bench(
    config: str, cases: list[str] | None, work: Path, out: Path, bench_dir: Path | None, *, fresh: bool = True
) -> dict[str, Any]:
    """One ``logproc bench`` run; ``fresh`` drops the runs' folders first (mission features
    are recomputed; the maps, kept apart, are reused)."""
    cmd = [sys.executable, "-m", "logproc", "--quiet", "bench", "--configs", config, "--work-dir", str(work),
           "--out", str(out)] + (["--overwrite"] if fresh else [])
    if (RECIPES / f"{config}.toml").is_file():
        cmd += ["--recipes-dir", str(RECIPES)]
    if cases:
        cmd += ["--cases", ",".join(cases)]
    if bench_dir is not None:
        cmd += ["--bench-dir", str(bench_dir)]
    subprocess.run(cmd, check=False, cwd=REPO)
    return dict(json.loads(out.read_text()))


def _rows(doc: dict[str, Any], config: str) -> list[dict[str, Any]]:
    rows = []
    for run in doc["runs"]:
        if run["config"] != config or not run["ok"]:
            continue
        t = run["timings_s"]
        n = max(1, run["n_gt"])
        stages = {s: t.get(s, 0.0) / n for s in LOCALIZE_STAGES if s in t}
        rows.append({
            "case": run["case"], "frames": run["n_gt"], "stages_s_per_frame": stages,
            "localize_s": sum(t.get(s, 0.0) for s in LOCALIZE_STAGES),
            "map_s": t.get("map_total", 0.0),
            "recall": run.get("recall", []),
        })
    return rows


def _pooled(rows: list[dict[str, Any]]) -> dict[str, float]:
    frames = sum(r["frames"] for r in rows)
    seconds = sum(r["localize_s"] for r in rows)
    return {"frames": frames, "localize_s": seconds, "s_per_frame": seconds / max(1, frames),
            "frames_per_s": frames / seconds if seconds else math.nan}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", default="default,full", help="recipes to time (plain is always added)")
    ap.add_argument("--cases", default=None, help="bench cases (default: all)")
    ap.add_argument("--load", type=int, default=2, help="CPU-bound processes beside the loaded run (0: none)")
    ap.add_argument("--loaded-configs", default="default", help="configurations also timed under load")
    ap.add_argument("--bench-dir", type=Path, default=None)
    ap.add_argument("--work-dir", type=Path, default=REPO / "benchmarks" / "results" / "tmp" / "speed")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "speed.json")
    args = ap.parse_args()
    configs = [c for c in args.configs.split(",") if c] + ["plain"]
    cases = args.cases.split(",") if args.cases else None
    result: dict[str, Any] = {"command": " ".join(sys.argv), "cpus": len(os.sched_getaffinity(0)), "quiet": {}, "loaded": {}}
    for config in configs:
        # the first run builds the map; the second, timed, reuses it
        _bench(config, cases, args.work_dir, args.work_dir / f"{config}-warm.json", args.bench_dir, fresh=False)
        doc = _bench(config, cases, args.work_dir, args.work_dir / f"{config}-quiet.json", args.bench_dir)
        warm = json.loads((args.work_dir / f"{config}-warm.json").read_text())
        rows = _rows(doc, config)
        for row, w in zip(rows, _rows(warm, config), strict=False):
            row["map_s"] = w["map_s"]
        result["quiet"][config] = {"rows": rows, "pooled": _pooled(rows)}
    for config in [c for c in args.loaded_configs.split(",") if c] if args.load else []:
        stop = multiprocessing.Event()
        burners = [multiprocessing.Process(target=_burn, args=(stop,), daemon=True) for _ in range(args.load)]
        for b in burners:
            b.start()
        time.sleep(1.0)
        try:
            doc = _bench(config, cases, args.work_dir, args.work_dir / f"{config}-loaded.json", args.bench_dir)
        finally:
            stop.set()
            for b in burners:
                b.join()
        rows = _rows(doc, config)
        result["loaded"][config] = {"rows": rows, "pooled": _pooled(rows), "load_processes": args.load}
    plain = result["quiet"]["plain"]["pooled"]["frames_per_s"]
    lines = ["| configuration | case | frames | " + " | ".join(f"{s} s/f" for s in LOCALIZE_STAGES)
             + " | localize s/frame | frames/s | map s/map-run | recall tight/loose |",
             "|---" * (len(LOCALIZE_STAGES) + 7) + "|"]
    for config, block in result["quiet"].items():
        for r in block["rows"]:
            st = r["stages_s_per_frame"]
            rec = "/".join(f"{100 * x:.1f}" for x in r["recall"])
            lines.append(f"| {config} | {r['case']} | {r['frames']} | " + " | ".join(f"{st.get(s, 0.0):.3f}" for s in LOCALIZE_STAGES)
                         + f" | {r['localize_s'] / max(1, r['frames']):.3f} | {r['frames'] / max(1e-9, r['localize_s']):.2f} | {r['map_s']:.1f} | {rec} |")
        p = block["pooled"]
        lines.append(f"| **{config}** | all | {p['frames']} | " + " | ".join("" for _ in LOCALIZE_STAGES)
                     + f" | **{p['s_per_frame']:.3f}** | **{p['frames_per_s']:.2f}** | | |")
    lines.append("")
    for config, block in result["quiet"].items():
        fps = block["pooled"]["frames_per_s"]
        line = f"- {config}: {fps:.2f} frames/s quiet, {fps / plain:.2f} x plain"
        if config in result["loaded"]:
            loaded = result["loaded"][config]["pooled"]["frames_per_s"]
            line += f"; {loaded:.2f} frames/s beside {args.load} busy processes = {loaded / fps:.2f} x quiet"
        lines.append(line)
    text = "\n".join(lines) + "\n"
    sys.stdout.write(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    args.out.with_suffix(".md").write_text(f"`{result['command']}`\n\n" + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
