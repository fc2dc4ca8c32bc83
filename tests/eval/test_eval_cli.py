"""``logproc eval``: files in, report out, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from eval_helpers import make_results, poses_of, write_output_mcap, write_tum

from logproc.cli import main
from logproc.eval.trajectory import Trajectory


def test_eval_tum_against_tum(tmp_path: Path, gt: Trajectory, gt_tum: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    keep = [i for i in range(len(gt)) if i % 4 != 0]  # 30 of 40
    est = write_tum(tmp_path / "est.tum", gt.stamps_ns[keep].tolist(), poses_of(gt.subset(keep)),
                    negate=True)
    out = tmp_path / "r.json"
    md = tmp_path / "r.md"
    code = main(["eval", str(est), "--gt", str(gt_tum), "--json", str(out),
                 "--markdown", str(md), "--plots", str(tmp_path / "plots"), "--quiet"])
    assert code == 0
    doc = json.loads(out.read_text())
    # Negated quaternions are the same rotations: the 30 estimates are exact.
    assert [r["recall"] for r in doc["recall"]] == [0.75, 0.75]
    assert doc["rotation_error_deg"]["max"] < 1e-4
    assert doc["sources"]["thresholds_from"] == "paper defaults"
    assert md.read_text() in capsys.readouterr().out
    assert (tmp_path / "plots" / "cumulative_errors.png").is_file()


def test_eval_thresholds_offset_and_alignment_options(tmp_path: Path, gt: Trajectory,
                                                      gt_tum: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    moved = gt.transformed(np.eye(3), np.array([0.0, 0.0, 0.3]))
    late = (gt.stamps_ns + 100_000_000_000).tolist()  # 100 s later: no overlap
    est = write_tum(tmp_path / "est.tum", late, poses_of(moved))
    out = tmp_path / "r.json"
    args = ["eval", str(est), "--gt", str(gt_tum), "--json", str(out), "--quiet"]
    capsys.readouterr()
    assert main(args) == 1  # nothing matched a GT stamp: an error, as in evo
    captured = capsys.readouterr()
    assert captured.out == "" and not out.exists()
    assert captured.err.splitlines() == [
        f"logproc: error: {est}: none of the 40 estimated poses lies within 0.001 s of a GT "
        f"stamp of {gt_tum} (check --t-offset / --t-max-diff and the time base of both files)"
    ]
    assert main([*args, "--t-offset", "-100", "--thresholds", "0.2,5", "0.4,5"]) == 0
    doc = json.loads(out.read_text())
    assert [r["recall"] for r in doc["recall"]] == [0.0, 1.0]
    assert main([*args, "--t-offset", "-100", "--align", "se3", "--thresholds", "0.01,1"]) == 0
    assert json.loads(out.read_text())["recall"][0]["recall"] == 1.0


def test_eval_output_recording_with_status_breakdown(tmp_path: Path, gt: Trajectory,
                                                     gt_tum: Path) -> None:
    rec = write_output_mcap(tmp_path / "out.mcap", make_results(gt))
    out = tmp_path / "r.json"
    assert main(["eval", str(rec), "--gt", str(gt_tum), "--json", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["counts"]["estimates"] == 32
    assert [r["recall"] for r in doc["recall"]] == [0.6, 0.8]
    groups = {g["status"]: g for g in doc["by_status"]}
    assert groups["failed"]["n"] == 8 and groups["anchor"]["recall"] == [1.0, 1.0]
    assert doc["sources"]["estimate"]["topic"] == "/logproc/camera_pose"


def test_eval_results_only_recording_uses_their_poses(tmp_path: Path, gt: Trajectory,
                                                      gt_tum: Path) -> None:
    rec = write_output_mcap(tmp_path / "out.mcap", make_results(gt), camera_pose=False)
    out = tmp_path / "r.json"
    assert main(["eval", str(rec), "--gt", str(gt_tum), "--json", str(out), "--quiet"]) == 0
    assert json.loads(out.read_text())["recall"][1]["recall"] == 0.8


def test_eval_picks_the_bench_case_thresholds(tmp_path: Path, gt: Trajectory) -> None:
    case = tmp_path / "bench" / "c1"
    case.mkdir(parents=True)
    gt_path = write_tum(case / "query_gt.tum", gt.stamps_ns.tolist(), poses_of(gt))
    manifest = {"cases": {"c1": {
        "files": {"map": "map.mcap", "query": "query.mcap", "query_gt": "query_gt.tum"},
        "thresholds": {"tight": [0.02, 5.0], "loose": [0.1, 15.0]}, "n_query": 40}}}
    (tmp_path / "bench" / "manifest.json").write_text(json.dumps(manifest))
    out = tmp_path / "r.json"
    assert main(["eval", str(gt_path), "--gt", str(gt_path), "--json", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["config"]["thresholds"] == [[0.02, 5.0], [0.1, 15.0]]
    assert doc["sources"]["thresholds_from"] == "bench case c1"
    assert [r["recall"] for r in doc["recall"]] == [1.0, 1.0]


def test_eval_bad_inputs_give_one_line_and_exit_1(tmp_path: Path, gt_tum: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(tmp_path / "nope.tum"), "--gt", str(gt_tum)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope.tum: estimate not found" in err
    bad = tmp_path / "bad.tum"
    bad.write_text("1700000000.0 1 2 3\n")
    assert main(["eval", str(bad), "--gt", str(gt_tum)]) == 1
    err = capsys.readouterr().err
    assert "bad.tum" in err and "line 1" in err and "Traceback" not in err
    empty = tmp_path / "empty.tum"
    empty.write_text("# nothing\n")
    assert main(["eval", str(gt_tum), "--gt", str(empty)]) == 1
    assert "no poses" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["eval", str(gt_tum), "--gt", str(gt_tum), "--thresholds", "0.1"])
    assert main(["eval", str(gt_tum), "--gt", str(gt_tum), "--thresholds", "0,5"]) == 1
    assert "positive" in capsys.readouterr().err


def test_eval_warns_about_a_pose_direction_mixup(tmp_path: Path, gt: Trajectory, gt_tum: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    est = write_tum(tmp_path / "est.tum", gt.stamps_ns.tolist(), [p.inverse() for p in poses_of(gt)])
    assert main(["eval", str(est), "--gt", str(gt_tum), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "| 40 | 40 (100.0 %) | 0.0 % | 0.0 % |" in captured.out
    assert "look like cam_from_world" in captured.err

