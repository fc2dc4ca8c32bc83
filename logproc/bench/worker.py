"""One benchmark run in its own process: ``python -m logproc.bench.worker SPEC.json``.

Runs the configuration on the case, scores its estimate against the case's ground truth and
writes ``result.json`` (the spec's ``result``), plus ``eval.json`` / ``eval.md`` (and plots) in
the run folder. The parent reads the peak memory of this process from ``os.wait4``.
"""

from __future__ import annotations

import json
import resource
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from logproc.errors import LogprocError
from logproc.eval.manifest import BenchCase
from logproc.eval.metrics import EvalConfig, Threshold
from logproc.threads import configure_threads


def _case(doc: dict[str, Any]) -> BenchCase:
    return BenchCase(
        name=doc["name"],
        dir=Path(doc["dir"]),
        map_recording=Path(doc["map"]),
        query_recording=Path(doc["query"]),
        query_gt=Path(doc["query_gt"]),
        thresholds=tuple(Threshold(float(t), float(r)) for t, r in doc["thresholds"]),
        n_query=int(doc["n_query"]),
        container=str(doc["container"]),
    )


def run_spec(spec: dict[str, Any]) -> dict[str, Any]:
    from logproc.bench.runner import EVAL_STAGE, resolve_configuration
    from logproc.eval.metrics import evaluate
    from logproc.eval.report import result_to_dict, to_markdown, write_json, write_markdown
    from logproc.eval.sources import load_estimate, load_ground_truth

    case = _case(spec["case"])
    work_dir = Path(spec["work_dir"])
    config = resolve_configuration(spec["config"], Path(spec["recipes_dir"]))
    output = config.run(case, work_dir, quiet=bool(spec.get("quiet", True)))
    timings = dict(output.timings_s)
    start = time.perf_counter()
    gt = load_ground_truth(case.query_gt)
    est = load_estimate(output.estimate)
    meta: dict[str, object] = {
        "label": f"{config.name} on {case.name}",
        "config": config.name,
        "case": case.name,
        "estimate": est.describe(),
        "ground_truth": gt.describe(),
        "thresholds_from": f"bench case {case.name}",
    }
    res = evaluate(gt.trajectory, est.trajectory, EvalConfig(thresholds=case.thresholds),
                   results=est.results, meta=meta)
    write_json(work_dir / "eval.json", result_to_dict(res))
    write_markdown(work_dir / "eval.md", to_markdown(res, title=str(meta["label"])))
    timings[EVAL_STAGE] = time.perf_counter() - start  # plotting is not part of scoring
    if spec.get("plots"):
        from logproc.eval.plots import write_plots

        write_plots(res, work_dir / "plots")
    return {
        "ok": True,
        "estimate": str(output.estimate),
        "n_gt": res.n_gt,
        "n_matched": res.n_matched,
        "within": [int(res.within(k).sum()) for k in range(len(case.thresholds))],
        "translation_median_m": _finite(res.translation.median),
        "rotation_median_deg": _finite(res.rotation.median),
        "translation_errors_m": [float(v) for v in res.translation_errors_m if v == v],
        "rotation_errors_deg": [float(v) for v in res.rotation_errors_deg if v == v],
        "timings_s": timings,
        "report": str(work_dir / "eval.json"),
    }


def _finite(x: float) -> float | None:
    return x if x == x else None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m logproc.bench.worker SPEC.json", file=sys.stderr)
        return 2
    spec = json.loads(Path(argv[0]).read_text())
    configure_threads()  # the parent's choice arrives through OMP_NUM_THREADS
    result_path = Path(spec["result"])
    try:
        doc = run_spec(spec)
        code = 0
    except LogprocError as err:
        doc, code = {"ok": False, "error": err.one_line()}, 1
        print(f"logproc bench: error: {err.one_line()}", file=sys.stderr)
    except Exception as err:  # a crash of the configuration is a row with its error
        traceback.print_exc()
        doc, code = {"ok": False, "error": f"{type(err).__name__}: {err}"}, 1
    doc["children_maxrss_kib"] = int(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    # its own peak too, so a table can be rebuilt from the run folders (logproc bench --collect)
    doc["self_maxrss_kib"] = int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    from logproc.eval.report import write_json

    write_json(result_path, doc)
    return code


if __name__ == "__main__":
    sys.exit(main())
