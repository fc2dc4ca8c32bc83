"""The benchmark runner on a bench made in tmp_path (gt, file: and recipe configurations)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from eval_helpers import make_gt, poses_of, write_tum

from logproc.bench.runner import (
    RecipeConfiguration,
    RunResult,
    expand_configurations,
    pipeline_total,
    recipe_names,
    resolve_configuration,
    run_bench,
)
from logproc.bench.worker import run_spec
from logproc.cli import main
from logproc.errors import RecipeError
from logproc.eval.manifest import load_manifest


def _bench(root: Path) -> Path:
    """Two accuracy cases (20 and 30 query frames) and one case without thresholds."""
    bench = root / "bench"
    cases = {}
    for name, n in (("alpha", 20), ("beta", 30)):
        (bench / name).mkdir(parents=True)
        gt = make_gt(n, seed=n)
        write_tum(bench / name / "query_gt.tum", gt.stamps_ns.tolist(), poses_of(gt))
        cases[name] = {
            "files": {"map": "map.mcap", "query": "query.mcap", "query_gt": "query_gt.tum"},
            "thresholds": {"tight": [0.05, 5.0], "loose": [0.25, 15.0]},
            "n_query": n,
            "container": "ros2_mcap",
        }
    cases["imu_only"] = {"files": {"recording": "rec"}, "thresholds": None}
    bench.mkdir(exist_ok=True)
    (bench / "manifest.json").write_text(json.dumps({"cases": cases}))
    return bench


def _estimates(root: Path) -> str:
    """Per case: alpha exact but its first 5 frames dropped, beta 0.1 m off (tight fails)."""
    out = root / "est"
    out.mkdir()
    a = make_gt(20, seed=20).subset(list(range(5, 20)))
    write_tum(out / "alpha.tum", a.stamps_ns.tolist(), poses_of(a))
    b = make_gt(30, seed=30)
    b = b.transformed(np.eye(3), np.array([0.1, 0.0, 0.0]))
    write_tum(out / "beta.tum", b.stamps_ns.tolist(), poses_of(b))
    return str(out / "{case}.tum")


def test_manifest_lists_accuracy_cases_only(tmp_path: Path) -> None:
    manifest = load_manifest(_bench(tmp_path))
    assert [c.name for c in manifest.cases] == ["alpha", "beta"]
    assert "imu_only" in manifest.skipped
    assert manifest.case("beta").thresholds[1].translation_m == 0.25


def test_bench_gt_and_file_configurations(tmp_path: Path) -> None:
    manifest = load_manifest(_bench(tmp_path))
    pattern = _estimates(tmp_path)
    configs = ["gt", f"file:{pattern}", "file:/nonexistent/{case}.tum"]
    res = run_bench(manifest, configs, recipes_dir=tmp_path / "recipes",
                    work_dir=tmp_path / "work", quiet=True, timeout_s=120)
    by = {(r.config, r.case): r for r in res.runs}
    assert all(by[("gt", c)].ok and by[("gt", c)].recall(0) == 1.0 for c in ("alpha", "beta"))
    alpha, beta = by[(configs[1], "alpha")], by[(configs[1], "beta")]
    assert alpha.recall(0) == pytest.approx(15 / 20) and alpha.n_matched == 15
    assert beta.recall(0) == 0.0 and beta.recall(1) == 1.0
    assert beta.translation_median_m == pytest.approx(0.1)
    assert alpha.peak_rss_mib > 10 and "eval" in alpha.timings_s
    # The failing configuration gives rows with its error; the others ran.
    bad = by[(configs[2], "alpha")]
    assert not bad.ok and "estimate file not found" in bad.error
    pooled = res.pooled(configs[1])
    assert pooled["recall"] == [pytest.approx(15 / 50), pytest.approx(45 / 50)]
    assert res.pooled(configs[2])["n_gt"] == 50 and res.pooled(configs[2])["recall"] == [0.0, 0.0]
    table = res.table()
    assert table.count("\n| **") == 3
    assert "| **gt** | all | 50 | 100.0 | 100.0 |" in table
    assert "error: " in table
    doc = res.to_dict()
    json.dumps(doc, allow_nan=False)
    assert doc["pooled"][0]["recall"] == [1.0, 1.0]


def test_recipes_are_configurations_as_they_appear(tmp_path: Path) -> None:
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    assert expand_configurations(["all"], recipes) == ["gt"]
    (recipes / "fast.toml").write_text('name = "fast"\n')
    assert recipe_names(recipes) == ["fast"]
    assert expand_configurations(["all", "gt"], recipes) == ["gt", "fast"]
    config = resolve_configuration("fast", recipes)
    assert isinstance(config, RecipeConfiguration) and config.recipe.endswith("fast.toml")
    with pytest.raises(RecipeError, match="unknown configuration"):
        expand_configurations(["nope"], recipes)
    # a candidates' folder adds to the packaged presets; its own file wins over a preset's
    assert expand_configurations(["default", "fast"], recipes) == ["default", "fast"]
    assert resolve_configuration("default", recipes).recipe == "default"  # type: ignore[attr-defined]
    (recipes / "default.toml").write_text('name = "default"\n')
    assert resolve_configuration("default", recipes).recipe.endswith("default.toml")  # type: ignore[attr-defined]


def test_pipeline_total_does_not_count_stages_twice() -> None:
    assert pipeline_total({"map_a": 1.0, "map_total": 1.5, "b": 2.0, "localize_total": 2.5,
                           "eval": 9.0}) == 4.0
    assert pipeline_total({"a": 1.0, "total": 3.0}) == 3.0
    assert pipeline_total({"a": 1.0, "b": 2.0, "eval": 5.0}) == 3.0


@dataclass
class _CaseRun:
    output: Path
    timings_s: dict[str, float]


def test_recipe_runs_through_the_pipeline_hook(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _bench(tmp_path)
    recipes = tmp_path / "recipes"
    recipes.mkdir()
    (recipes / "fake.toml").write_text('name = "fake"\n')
    calls = []

    def run_case(map_recording: Path, query_recording: Path, recipe: str, work_dir: Path, *,
                 quiet: bool, map_root: Path | None = None) -> _CaseRun:
        calls.append((map_recording.name, query_recording.name, recipe, quiet))
        gt_file = query_recording.parent / "query_gt.tum"
        out = work_dir / "out.tum"
        out.write_text(gt_file.read_text())
        return _CaseRun(out, {"global_match": 2.0, "total": 3.0})

    import logproc.bench.case

    monkeypatch.setattr(logproc.bench.case, "run_case", run_case)
    case = load_manifest(bench).case("alpha")
    work = tmp_path / "w"
    work.mkdir()
    doc = run_spec({"config": "fake", "recipes_dir": str(recipes),
                    "case": case.to_dict() | {"dir": str(case.dir)}, "work_dir": str(work),
                    "result": str(work / "result.json"), "quiet": True})
    assert calls == [("map.mcap", "query.mcap", str(recipes / "fake.toml"), True)]
    assert doc["ok"] and doc["within"] == [20, 20]
    assert doc["timings_s"]["global_match"] == 2.0 and doc["timings_s"]["eval"] > 0
    assert (work / "eval.json").is_file()


def test_bench_cli_writes_table_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = _bench(tmp_path)
    out = tmp_path / "res" / "bench.json"
    code = main(["bench", "--bench-dir", str(bench), "--configs", "gt", "--cases", "beta",
                 "--work-dir", str(tmp_path / "work"), "--out", str(out), "--plots", "--quiet"])
    assert code == 0
    assert "| **gt** | all | 30 | 100.0 | 100.0 |" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["configs"] == ["gt"] and [r["case"] for r in doc["runs"]] == ["beta"]
    assert math.isfinite(doc["runs"][0]["peak_rss_mib"])
    assert out.with_suffix(".md").is_file()
    assert (tmp_path / "work" / "gt" / "beta" / "plots" / "trajectory_topdown.png").is_file()
    assert main(["bench", "--bench-dir", str(tmp_path / "none")]) == 1
    assert "manifest not found" in capsys.readouterr().err


def test_bench_collect_rebuilds_the_table_from_run_folders(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bench = _bench(tmp_path)
    work = tmp_path / "work"
    assert main(["bench", "--bench-dir", str(bench), "--configs", "gt", "--cases", "beta",
                 "--work-dir", str(work), "--out", str(tmp_path / "a.json"), "--quiet"]) == 0
    ran = capsys.readouterr().out
    code = main(["bench", "--bench-dir", str(bench), "--configs", "gt", "--cases", "beta,alpha",
                 "--work-dir", str(work), "--out", str(tmp_path / "b.json"), "--quiet", "--collect"])
    assert code == 1  # alpha was never run
    collected = json.loads((tmp_path / "b.json").read_text())
    by_case = {r["case"]: r for r in collected["runs"]}
    assert by_case["beta"]["ok"] and by_case["beta"]["within"] == [30, 30]
    assert not by_case["alpha"]["ok"] and "not run" in by_case["alpha"]["error"]
    assert by_case["beta"]["peak_rss_mib"] > 0  # the worker's own peak, from result.json
    assert "| **gt** | all | 30 | 100.0 | 100.0 |" in ran


def test_wrong_counts_localized_frames_outside_the_loose_threshold() -> None:
    run = RunResult("c", "case", ok=True, n_gt=10, n_matched=8, within=[5, 7])
    assert run.wrong() == pytest.approx(0.1)  # 8 reported, 7 within loose: 1 of 10 confidently wrong
    assert run.to_dict()["wrong"] == pytest.approx(0.1)
    assert math.isnan(RunResult("c", "case", ok=False).wrong())
