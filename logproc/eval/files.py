"""Scoring result files: what `logproc run`, `demo` and `batch` print after localizing."""

from __future__ import annotations

from pathlib import Path


def evaluate_files(estimate: Path, gt: Path, work: Path) -> str:
    """Score an estimate (output recording or TUM) against ground truth (TUM or recording)
    with the bench case's thresholds when GT is a bench file, else the paper's; write
    ``work/eval.json`` and ``work/eval.md``; return the markdown."""
    from logproc.eval.manifest import thresholds_for_file
    from logproc.eval.metrics import DEFAULT_THRESHOLDS, EvalConfig, evaluate
    from logproc.eval.report import result_to_dict, to_markdown, write_json, write_markdown
    from logproc.eval.sources import load_estimate, load_ground_truth

    case = thresholds_for_file(gt) if gt.is_file() else None
    thresholds = case[1] if case is not None else DEFAULT_THRESHOLDS
    truth, est = load_ground_truth(gt), load_estimate(estimate)
    res = evaluate(truth.trajectory, est.trajectory, EvalConfig(thresholds=thresholds), results=est.results)
    text = to_markdown(res, title=f"{estimate.name} vs {gt.name}")
    write_json(work / "eval.json", result_to_dict(res))
    write_markdown(work / "eval.md", text)
    return text
