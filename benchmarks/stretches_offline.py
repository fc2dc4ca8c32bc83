"""What the stretch check (`[consensus] stretches`) would drop from bench outputs already run.

Reads each case's output MCAP and eval.json under WORK_DIR/CONFIG/ (a `logproc bench` work
dir) for every CONFIG given, runs `conflicting_stretches` on the poses as written (the final
consensus reach 10, the default's) and prints, per case where it acts, how many of the frames
it drops were within the tight and loose thresholds, and the totals:

    python benchmarks/stretches_offline.py WORK_DIR CONFIG [CONFIG ...] [--out FILE.json]

The outputs carry no linked points, so the slack that scales with the distance to them is left
out: two poses are judged to agree a little more strictly than in the pipeline.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("work_dir", type=Path)
    parser.add_argument("configs", nargs="+")
    parser.add_argument("--reach", type=int, default=10)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    from logproc.eval.sources import load_estimate
    from logproc.localization.motion import conflicting_stretches
    from logproc.localization.state import FrameState

    rows = []
    totals = {"cases": 0, "acted": 0, "dropped": 0, "tight": 0, "loose": 0}
    for config in args.configs:
        for output in sorted((args.work_dir / config).glob(f"*/{config}.mcap")):
            case_dir = output.parent
            if not (case_dir / "eval.json").is_file():
                continue
            results = load_estimate(output).results or []
            states = [
                FrameState(status=r.status, cam_from_world=r.world_from_cam.inverse(), num_inliers=r.num_inliers)
                if r.world_from_cam is not None else FrameState()
                for r in results
            ]
            dropped = conflicting_stretches(states, args.reach)
            totals["cases"] += 1
            if not dropped:
                continue
            ev = json.loads((case_dir / "eval.json").read_text())
            t_err, r_err = ev["frames"]["translation_error_m"], ev["frames"]["rotation_error_deg"]
            (tt, tr), (lt, lr) = ev["config"]["thresholds"]
            within = [(t_err[i] <= tt and r_err[i] <= tr, t_err[i] <= lt and r_err[i] <= lr) for i in dropped]
            row = {"config": config, "case": case_dir.name, "dropped": len(dropped),
                   "tight": sum(a for a, _ in within), "loose": sum(b for _, b in within)}
            rows.append(row)
            totals["acted"] += 1
            for k in ("dropped", "tight", "loose"):
                totals[k] += row[k]
            print(f"{config:12s} {case_dir.name:28s} drops {row['dropped']:3d}: {row['tight']} within tight, "
                  f"{row['loose']} within loose, {row['dropped'] - row['loose']} wrong")
    print(f"{totals['cases']} case outputs, acted on {totals['acted']}: {totals['dropped']} frames dropped, "
          f"{totals['tight']} within tight, {totals['loose']} within loose")
    if args.out is not None:
        args.out.write_text(json.dumps({"rows": rows, "totals": totals, "configs": args.configs, "reach": args.reach}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
