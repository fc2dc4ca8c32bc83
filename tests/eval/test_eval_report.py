"""JSON / markdown reports and PNG plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from eval_helpers import make_results

from logproc.eval.metrics import EvalConfig, Threshold, evaluate
from logproc.eval.plots import top_down_axes, write_plots
from logproc.eval.report import result_to_dict, to_markdown, write_json
from logproc.eval.trajectory import Trajectory

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _result(gt: Trajectory):  # type: ignore[no-untyped-def]
    results = make_results(gt)
    return evaluate(gt, Trajectory.from_results(results), EvalConfig(), results=results,
                    meta={"label": "test"})


def test_json_report_is_strict_json_with_every_section(tmp_path: Path, gt: Trajectory) -> None:
    res = _result(gt)
    path = tmp_path / "out" / "report.json"
    write_json(path, result_to_dict(res))
    doc = json.loads(path.read_text())
    assert doc["counts"] == {"gt_frames": 40, "estimates": 32, "associated": 32, "missing": 8}
    assert [r["recall"] for r in doc["recall"]] == [0.6, 0.8]
    assert doc["config"]["thresholds"] == [[0.1, 5.0], [0.5, 15.0]]
    assert doc["ape"]["n_pairs"] == 32 and doc["rpe"]["n_pairs"] == 31
    assert {g["status"] for g in doc["by_status"]} == {"anchor", "temporal", "refined", "failed"}
    frames = doc["frames"]
    assert len(frames["stamp_ns"]) == 40
    assert frames["translation_error_m"][4] is None and frames["status"][4] == "failed"
    assert "logproc" in doc["versions"]
    # Written through a temp file and a rename: nothing else is left in the folder.
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]


def test_markdown_has_the_paper_table_and_breakdown(gt: Trajectory) -> None:
    text = to_markdown(_result(gt), title="t")
    assert "| 40 | 32 (80.0 %) | 60.0 % | 80.0 % |" in text
    assert "| temporal | 8 | 20.0 % | 0.0 % | 100.0 % | 0.2000 |" in text
    assert "APE | translation part (m)" in text


def test_plots_are_written_as_png(tmp_path: Path, gt: Trajectory) -> None:
    paths = write_plots(_result(gt), tmp_path / "plots")
    assert [p.name for p in paths] == [
        "trajectory_topdown.png", "errors_over_time.png", "cumulative_errors.png",
    ]
    for p in paths:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000


def test_plots_of_an_estimate_with_no_pose(tmp_path: Path, gt: Trajectory) -> None:
    res = evaluate(gt, Trajectory.empty(), EvalConfig(thresholds=(Threshold(0.1, 5.0),)))
    for p in write_plots(res, tmp_path):
        assert p.read_bytes().startswith(PNG_MAGIC)


def test_top_down_drops_the_flattest_axis() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [5.0, 0.1, 2.0], [1.0, 0.05, -3.0]])  # y is "up"
    assert top_down_axes(pts) == (0, 2)
    assert top_down_axes(pts, "xy") == (0, 1)
