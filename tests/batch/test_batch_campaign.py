"""Campaign files (validation, paths, fingerprints), chunk cutting, and the CLI's errors."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
from pathlib import Path
from typing import Any

import pytest

from logproc.batch.campaign import file_identity, load_campaign, mission_fingerprint
from logproc.batch.mission import (
    MissionJob,
    chunk_options,
    cut_chunks,
    plan_mission,
    planned_frames,
)
from logproc.cli import main
from logproc.errors import BatchError, RecipeError
from logproc.geometry import Camera
from logproc.io.recording import ReadOptions

CAM = Camera(320, 240, 200.0, 200.0, 160.0, 120.0)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "campaign.toml"
    path.write_text(text)
    return path


MINIMAL = '[map]\nrecording = "survey.mcap"\n[[missions]]\nrecording = "dives/dive-01.mcap"\n'


def test_minimal_campaign_defaults_and_relative_paths(tmp_path: Path) -> None:
    c = load_campaign(_write(tmp_path, MINIMAL))
    assert c.name == "campaign" and c.recipe.name == "default"
    assert c.out_dir == tmp_path / "campaign-out"
    assert c.map.recording == tmp_path / "survey.mcap" and c.map.directory is None
    (m,) = c.missions
    assert m.name == "dive-01" and m.recording == tmp_path / "dives" / "dive-01.mcap"
    assert m.recipe is c.recipe and m.ground_truth is None and m.chunk_frames == 0
    assert c.cpus_per_task == 1 and c.gpus_per_task == 0 and c.max_retries == 3 and not c.copy_input


def test_full_campaign(tmp_path: Path) -> None:
    (tmp_path / "mine.toml").write_text('extends = "default"\nname = "mine"\n[retrieval]\ntop_k = 3\n')
    c = load_campaign(_write(tmp_path, """
name = "reef"
recipe = "mine.toml"
out_dir = "results"
chunk_frames = 50
cpus_per_task = 2
gpus_per_task = 0.5
[map]
directory = "maps/reef"
[[missions]]
name = "a"
recording = "a.mcap"
ground_truth = "a.tum"
time_range_s = ["1700000000.5", 1700000010]
every_nth = 2
camera_topic = "/cam/image"
[[missions]]
recording = "b.mcap"
recipe = "default"
chunk_frames = 0
max_rate_hz = 2
"""))
    assert c.name == "reef" and c.recipe.name == "mine" and c.out_dir == tmp_path / "results"
    assert c.map.directory == tmp_path / "maps" / "reef" and c.cpus_per_task == 2 and c.gpus_per_task == 0.5
    a, b = c.missions
    assert a.recipe.retrieval.top_k == 3 and a.ground_truth == tmp_path / "a.tum"
    assert a.options.start_ns == 1_700_000_000_500_000_000 and a.options.end_ns == 1_700_000_010_000_000_000
    assert a.options.every_nth == 2 and a.options.camera_topic == "/cam/image" and a.chunk_frames == 50
    assert b.name == "b" and b.recipe.name == "default" and b.chunk_frames == 0 and b.options.max_rate_hz == 2.0


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (MINIMAL + "colour = 3\n", ["unknown key 'colour'", "valid keys"]),
        (MINIMAL.replace("[map]\n", "[map]\nfps = 3\n"), ["unknown key 'fps' at [map]"]),
        (MINIMAL + "speed = 1\n", ["unknown key 'speed' at [[missions]] #1"]),
        ('[[missions]]\nrecording = "a.mcap"\n', ["no [map] table"]),
        ('[map]\nrecording = "s.mcap"\n', ["no missions"]),
        (MINIMAL.replace('recording = "survey.mcap"', 'recording = "s.mcap"\ndirectory = "m"'), ["exactly one of"]),
        (MINIMAL + '[[missions]]\nrecording = "other/dive-01.mcap"\n', ["two missions are named 'dive-01'"]),
        (MINIMAL + '[[missions]]\nrecording = "x.mcap"\nname = "../up"\n', ["plain folder name"]),
        (MINIMAL + '[[missions]]\nrecording = "map.mcap"\n', ["plain folder name"]),
        ("chunk_frames = true\n" + MINIMAL, ["'chunk_frames' at top level must be a int, got bool"]),
        ("chunk_frames = -1\n" + MINIMAL, ["must be >= 0"]),
        ("gpus_per_task = -1\n" + MINIMAL, ["'gpus_per_task' must be >= 0"]),
        (MINIMAL + 'every_nth = "2"\n', ["'every_nth'", "must be a int"]),
        (MINIMAL + "time_range_s = [1]\n", ["'time_range_s'", "two values"]),
        (MINIMAL + '[[missions]]\nname = "x"\n', ["has no recording"]),
        ("name = [\n", ["cannot read campaign"]),
    ],
)
def test_bad_campaigns_are_one_line_errors(tmp_path: Path, text: str, words: list[str]) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(BatchError) as info:
        load_campaign(path)
    line = info.value.one_line()
    assert str(path) in line and "\n" not in line
    for word in words:
        assert word in line


def test_unknown_recipe_is_reported(tmp_path: Path) -> None:
    with pytest.raises(RecipeError, match="unknown recipe 'nope'"):
        load_campaign(_write(tmp_path, 'recipe = "nope"\n' + MINIMAL))


def test_cli_bad_campaign_exit_1_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, MINIMAL + "colour = 3\n")
    assert main(["batch", str(path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("logproc: error: ") and "colour" in err and len(err.splitlines()) == 1
    assert main(["batch", str(tmp_path / "none.toml")]) == 1
    assert "campaign file not found" in capsys.readouterr().err


def test_ray_executor_without_ray_says_how_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # the map does not exist: the missing Ray is reported before any map work
    path = _write(tmp_path, MINIMAL)
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["batch", str(path), "--executor", "ray"]) == 1
    err = capsys.readouterr().err
    assert "pip install 'logproc[ray]'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "campaign-out").exists()


def test_fingerprint_follows_inputs_and_config_not_chunking(tmp_path: Path) -> None:
    (tmp_path / "dives").mkdir()
    (tmp_path / "dives" / "dive-01.mcap").write_bytes(b"x")
    (m,) = load_campaign(_write(tmp_path, MINIMAL)).missions
    fp = mission_fingerprint(m, "map1", copy_input=False)
    assert fp == mission_fingerprint(dataclasses.replace(m, chunk_frames=7), "map1", copy_input=False)
    assert fp != mission_fingerprint(m, "map2", copy_input=False)
    assert fp != mission_fingerprint(m, "map1", copy_input=True)
    tuned = dataclasses.replace(m.recipe, seed=1)
    assert fp != mission_fingerprint(dataclasses.replace(m, recipe=tuned), "map1", copy_input=False)
    assert fp != mission_fingerprint(dataclasses.replace(m, options=ReadOptions(every_nth=2)), "map1", copy_input=False)
    (tmp_path / "dives" / "dive-01.mcap").write_bytes(b"xy")  # the recording changed
    assert fp != mission_fingerprint(m, "map1", copy_input=False)
    assert file_identity(tmp_path / "nothing")["missing"] is True


def test_cut_chunks_time_ranges() -> None:
    frames = [(t, t + 5, CAM) for t in (10, 20, 30, 40, 50, 60, 70)]
    chunks = cut_chunks(frames, 3, start_ns=None, end_ns=99)
    assert [len(c.frames) for c in chunks] == [3, 3, 1]
    assert [(c.start_ns, c.end_ns) for c in chunks] == [(None, 40), (40, 70), (70, 99)]
    assert chunks[1].frames == ((40, 45), (50, 55), (60, 65)) and chunks[1].cameras == (CAM, CAM, CAM)
    assert [c.index for c in chunks] == [0, 1, 2]
    # a range is on log_time: two frames at the same log_time stay in one chunk
    same = [(t, i, None) for i, t in enumerate((10, 20, 30, 30, 30, 40, 50))]
    assert [len(c.frames) for c in cut_chunks(same, 2)] == [2, 3, 2]
    assert len(cut_chunks(frames, 100)) == 1
    with pytest.raises(BatchError):
        cut_chunks(frames, 0)


def test_chunks_read_back_exactly_the_decimated_frames(missions: list[Any], tmp_path: Path) -> None:
    """Decimation restarts when a recording is opened: chunks read every frame of their range
    and keep the planned ones, so their union is the whole-mission read, in order."""
    from logproc.recipes import Recipe

    options = ReadOptions(every_nth=2)
    path = missions[0].mission_path
    job = MissionJob("m", path, Recipe(), options, None, tmp_path, "fp", chunk_frames=2)
    plan = plan_mission(job)
    assert not isinstance(plan, BaseException) and hasattr(plan, "chunks")
    with options.open(path) as rec:
        whole = [(f.log_time_ns, f.stamp_ns) for f in rec.frames()]
    assert len(whole) == 4 and len(plan.chunks) == 2
    read = []
    for chunk in plan.chunks:
        with chunk_options(options, chunk).open(path) as rec:
            read += [(f.log_time_ns, f.stamp_ns) for f in planned_frames(rec.frames(), chunk, path)]
    assert read == whole


def test_address_needs_the_ray_executor(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["batch", str(_write(tmp_path, MINIMAL)), "--address", "auto"]) == 1
    assert "--address is for --executor ray" in capsys.readouterr().err


def test_summary_table_rows_and_mixed_thresholds(tmp_path: Path) -> None:
    from logproc.batch.mission import MissionOutcome
    from logproc.batch.summary import CampaignResult, summary_doc, summary_markdown

    counts = {"anchor": 5, "temporal": 2, "refined": 1, "failed": 2}
    a = MissionOutcome("a", "done", 10, counts, [{"translation_m": 0.1, "rotation_deg": 5.0, "recall": 0.75}], 3.25, 3.0, 2,
                       nodes=["h1/ray:aa", "h2/ray:bb"])
    b = MissionOutcome("b", "skipped", 10, counts, [{"translation_m": 0.2, "rotation_deg": 2.0, "recall": 0.5}])
    c = MissionOutcome("c", "failed", error="x.mcap: bad | worse\nline", trace="Traceback ...")
    result = CampaignResult("camp", tmp_path / "c.toml", tmp_path, "ray", tmp_path / "map", True, [a, b, c], 9.5)
    text = summary_markdown(result)
    assert "1 done, 1 skipped (done before), 1 failed; executor ray" in text
    assert "| a | done | 10 | 8 | 5 | 2 | 1 | 2 | 75.0 (0.1 m 5°) | 2 | 3.2 | 3.0 |  |" in text
    assert "| b | skipped | 10 | 8 |" in text and "50.0 (0.2 m 2°)" in text
    assert "| c | failed | – | – | – | – | – | – | – | – | 0.0 | 0.0 | x.mcap: bad \\| worse line |" in text
    doc = summary_doc(result)
    assert doc["totals"] == {"missions": 3, "done": 1, "skipped": 1, "failed": 1, "frames": 20, "localized": 16, "seconds": 3.25, "cpu_seconds": 3.0, "nodes": ["h1/ray:aa", "h2/ray:bb"]}
    assert "worker seconds on 2 nodes (h1/ray:aa, h2/ray:bb)" in text
    assert [m["output"] for m in doc["missions"]] == ["a/localized.mcap", "b/localized.mcap", None]
    assert "trace" not in doc["missions"][2] and doc["missions"][2]["error"].startswith("x.mcap")


def test_campaign_extrinsics(tmp_path: Path) -> None:
    (tmp_path / "calib").mkdir()
    (tmp_path / "calib" / "body_from_cam.yaml").write_text(
        "translation_xyz: [0.1, 0, 0]\nquat_xyzw: [0, 0, 0, 1]\n"
    )
    c = load_campaign(_write(tmp_path, '[map]\nrecording = "survey.mcap"\nextrinsic = "calib/body_from_cam.yaml"\n'
                             '[[missions]]\nrecording = "dive.mcap"\nimu_extrinsic = "tf:imu0"\n'))
    assert c.map.options.extrinsic.mode == "file" and c.map.options.extrinsic.path == tmp_path / "calib" / "body_from_cam.yaml"
    assert c.missions[0].options.imu_extrinsic.frame == "imu0"
    with pytest.raises(BatchError) as info:
        load_campaign(_write(tmp_path, '[map]\nrecording = "s.mcap"\nextrinsic = "nope.yaml"\n[[missions]]\nrecording = "d.mcap"\n'))
    assert "nope.yaml" in info.value.one_line() and "not found" in info.value.one_line()
