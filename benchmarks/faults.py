"""Fuzz the readers: N mutated recordings of every container, each read in a worker process
with a timeout, judged by :mod:`logproc.io.faults`.

Seeds are small valid recordings written by logproc's writer (MCAP ROS 2 zstd / lz4 / none,
MCAP Foxglove protobuf, ROS 1 bag, ROS 2 db3); the operators are truncation, one bit flip,
several bit flips, a byte edit, a zeroed block, inserted bytes, a record field edit (MCAP
and ROS 1 record headers; SQLite row edits for db3) and bad content written by the writer
(corrupt, empty, duplicate, zero-stamped or over-large frames). Cases cycle through seeds and
operators; each case's mutation comes from its own seed, so a run is reproducible.

    python benchmarks/faults.py [--cases 10000] [--seed 0] [--workers 2] [--timeout-s 20]

Prints cases tried, clear errors, counted losses, tracebacks, hangs, silent losses, inputs
changed and writes outside the input (the last five must be 0; exit 1 otherwise), with a
breakdown per seed and operator; saves ``benchmarks/results/faults.json``.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from logproc.io import faults

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=int, default=10_000, help="mutated inputs to read (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the case mutations (default 0)")
    parser.add_argument("--workers", type=int, default=2, help="reader processes (default 2)")
    parser.add_argument("--timeout-s", type=float, default=20.0, help="a case past this is a hang (default 20)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "faults.json")
    args = parser.parse_args()

    start = time.perf_counter()
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="logproc-faults-") as tmp:
        work = Path(tmp)
        seeds = faults.make_seeds(work / "seeds")
        tasks = list(faults.tasks(args.cases, seed=args.seed))
        done = 0

        def progress(_outcome: faults.Outcome) -> None:
            nonlocal done
            done += 1
            if done % 1000 == 0:
                print(f"  {done}/{len(tasks)} cases, {time.perf_counter() - start:.0f} s", file=sys.stderr)

        pool = faults.Pool(seeds, work, workers=args.workers, timeout_s=args.timeout_s)
        outcomes = pool.run(tasks, on_done=progress)
    seconds = time.perf_counter() - start

    kinds = collections.Counter(o.kind for o in outcomes)
    by_seed: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    by_operator: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for o in outcomes:
        by_seed[o.seed][o.kind] += 1
        by_operator[o.operator][o.kind] += 1
    summary = {
        "cases tried": len(outcomes),
        "clear errors": kinds["error"],
        "counted losses": kinds["loss"],
        "read back whole": kinds["ok"],
        "tracebacks": kinds["traceback"],
        "hangs": kinds["hang"],
        "silent losses": kinds["silent_loss"],
        "inputs changed": kinds["input_changed"],
        "writes outside the input": kinds["wrote_outside"],
    }
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        print(f"{key:<{width}}  {value}")
    print(f"{'seconds':<{width}}  {seconds:.1f} ({1000 * seconds / max(1, len(outcomes)):.1f} ms per case, {args.workers} workers)")
    header = ["ok", "error", "loss", *faults.BAD_KINDS]
    print("\nper seed / operator: " + " ".join(header))
    for name, table in (("seed", by_seed), ("operator", by_operator)):
        for key in sorted(table):
            print(f"  {name} {key:<16} " + " ".join(f"{table[key][k]:>5}" for k in header))
    bad = [o for o in outcomes if o.kind in faults.BAD_KINDS]
    for o in bad[:20]:
        print(f"BAD {o.kind}: {o.seed} {o.operator} {o.label}: {o.detail}")
    errors = collections.Counter(o.detail.split(": ", 1)[-1][:70] for o in outcomes if o.kind == "error")
    doc = {
        "command": " ".join(["python", "benchmarks/faults.py", *sys.argv[1:]]),
        "cases": args.cases,
        "seed": args.seed,
        "workers": args.workers,
        "timeout_s": args.timeout_s,
        "load_average_1min_at_start": round(load, 2),
        "seconds": round(seconds, 1),
        "summary": summary,
        "per_seed": {k: dict(v) for k, v in sorted(by_seed.items())},
        "per_operator": {k: dict(v) for k, v in sorted(by_operator.items())},
        "most_common_errors": errors.most_common(15),
        "bad": [vars(o) for o in bad[:50]],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"\nwrote {args.out}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
