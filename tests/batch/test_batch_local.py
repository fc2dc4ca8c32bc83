"""`logproc batch` with the local executor: every mission reported, failures isolated,
reruns skip finished missions, chunked runs equal whole runs."""

from __future__ import annotations

import contextlib
import io
import json
import socket
from pathlib import Path
from typing import Any

from batch_helpers import assert_same_results, summary_of, write_campaign

from logproc.cli import main
from logproc.records import LocalizationStatus


def test_campaign_reports_every_mission_and_failures_do_not_stop_others(local_run: dict[str, Any]) -> None:
    out = local_run["out"]
    assert local_run["rc"] == 1  # some missions failed
    missions = summary_of(out)
    assert [missions[n]["status"] for n in ("m0", "m1", "m2", "bad", "missing")] == [
        "done", "done", "done", "failed", "failed",
    ]
    for name in ("m0", "m1", "m2"):
        m = missions[name]
        assert m["frames"] == 8
        assert sum(m["counts"].values()) == 8
        assert set(m["counts"]) == {s.value for s in LocalizationStatus}
        assert m["localized"] == 8 - m["counts"]["failed"]
        assert m["error"] is None and m["seconds"] > 0
        assert m["nodes"] == [socket.gethostname()]  # the local executor runs in this process
        assert (out / name / "localized.mcap").is_file()
        assert (out / name / "done.json").is_file()
    # ground truth from a TUM file (m0) and from a recording (m1): recall figures
    for name in ("m0", "m1"):
        assert (out / name / "eval.json").is_file() and (out / name / "eval.md").is_file()
        recall = missions[name]["recall"]
        assert [r["translation_m"] for r in recall] == [0.1, 0.5]
        assert all(0.5 <= r["recall"] <= 1.0 for r in recall)
    assert missions["m2"]["recall"] is None and not (out / "m2" / "eval.json").exists()
    assert "truncated" in missions["bad"]["error"] and "corrupt.mcap" in missions["bad"]["error"]
    assert "no such file" in missions["missing"]["error"]
    assert missions["bad"]["output"] is None and not (out / "bad" / "done.json").exists()
    # the map was built once, into OUT_DIR/map
    doc = json.loads((out / "summary.json").read_text())
    assert doc["map"] == {"directory": str(out / "map"), "reused": False}
    assert doc["totals"]["done"] == 3 and doc["totals"]["failed"] == 2 and doc["totals"]["frames"] == 24
    assert doc["totals"]["nodes"] == [socket.gethostname()]
    table = (out / "summary.md").read_text()
    assert table in local_run["stdout"]
    rows = [line for line in table.splitlines() if line.startswith("| ")][1:]
    assert [r.split("|")[1].strip() for r in rows] == ["m0", "m1", "m2", "bad", "missing"]
    assert "recall % (0.1 m 5° / 0.5 m 15°)" in table


def test_mission_output_equals_pipeline_localize(local_run: dict[str, Any], missions: list[Any], recipe_file: Path) -> None:
    from logproc.batch.mission import torch_threads
    from logproc.localization.run import localize
    from logproc.recipes import load_recipe

    out = local_run["out"]
    reference = local_run["root"] / "reference.mcap"
    with torch_threads(1):
        localize(missions[1].mission_path, out / "map", reference, load_recipe(recipe_file), quiet=True)
    assert assert_same_results(out / "m1" / "localized.mcap", reference) == 8


def test_rerun_skips_done_missions(local_run: dict[str, Any]) -> None:
    out = local_run["out"]
    before = {n: (out / n / "localized.mcap").stat().st_mtime_ns for n in ("m0", "m1", "m2")}
    first = summary_of(out)
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        rc = main(["batch", str(local_run["campaign"]), "-q"])
    assert rc == 1
    again = summary_of(out)
    for name in ("m0", "m1", "m2"):
        assert again[name]["status"] == "skipped"
        assert again[name]["seconds"] == 0.0
        assert (out / name / "localized.mcap").stat().st_mtime_ns == before[name]
        # the figures of the run that produced the output are kept
        for key in ("frames", "counts", "recall", "localized"):
            assert again[name][key] == first[name][key]
    assert again["bad"]["status"] == "failed"  # failed missions are retried
    assert json.loads((out / "summary.json").read_text())["map"]["reused"] is True


def test_chunked_equals_unchunked_local(local_run: dict[str, Any], missions: list[Any], recipe_file: Path) -> None:
    root = local_run["root"]
    campaign = write_campaign(
        root / "chunked.toml", recipe=recipe_file, out_dir=root / "chunked", map_directory=local_run["out"] / "map",
        missions=[{"name": "m1", "recording": missions[1].mission_path, "chunk_frames": 3}],
    )
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["batch", str(campaign), "-q"]) == 0
    m1 = summary_of(root / "chunked")["m1"]
    assert m1["status"] == "done" and m1["chunks"] == 3  # 3 + 3 + 2 frames
    # the sequential part had work to do across the chunk boundaries
    assert m1["counts"]["temporal"] + m1["counts"]["refined"] > 0
    chunk_files = sorted((root / "chunked" / "m1" / "cache" / "chunks-3").glob("*.h5"))
    assert [p.name[-12:] for p in chunk_files] == ["chunk0000.h5", "chunk0001.h5", "chunk0002.h5"]
    assert assert_same_results(root / "chunked" / "m1" / "localized.mcap", local_run["out"] / "m1" / "localized.mcap") == 8
