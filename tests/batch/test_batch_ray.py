"""`logproc batch --executor ray` on a local Ray instance (2 CPUs): the same poses as the
local executor, whole and chunked; the map shipped once; lost workers retried."""

from __future__ import annotations

import contextlib
import io
import socket
from pathlib import Path
from typing import Any

import pytest
from batch_helpers import assert_same_results, summary_of, write_campaign

from logproc.batch import ExecutorConfig, MapParts, RayExecutor, load_campaign, run_campaign
from logproc.cli import main
from logproc.errors import BatchError


def _campaign(local_run: dict[str, Any], missions: list[Any], corrupt: Path, recipe: Path, name: str) -> Path:
    """The local run's missions again, against the local run's map."""
    root = local_run["root"]
    return write_campaign(
        root / f"{name}.toml", recipe=recipe, out_dir=root / name, map_directory=local_run["out"] / "map",
        missions=[
            {"name": "m0", "recording": missions[0].mission_path, "ground_truth": missions[0].mission_gt_tum},
            {"name": "m1", "recording": missions[1].mission_path, "ground_truth": missions[1].mission_gt_path},
            {"name": "m2", "recording": missions[2].mission_path},
            {"name": "bad", "recording": corrupt},
        ],
    )


def test_ray_campaign_equals_local_and_ships_the_map_once(
    ray_instance: Any, local_run: dict[str, Any], missions: list[Any], corrupt_mission: Path,
    recipe_file: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    puts: list[type] = []
    real_put = ray_instance.put

    def counting_put(value: Any, **kwargs: Any) -> Any:
        puts.append(type(value))
        return real_put(value, **kwargs)

    monkeypatch.setattr(ray_instance, "put", counting_put)
    campaign = load_campaign(_campaign(local_run, missions, corrupt_mission, recipe_file, "ray"))
    result = run_campaign(campaign, "ray", quiet=True)
    assert puts.count(MapParts) == 1  # once for the campaign, not once per mission
    assert [o.status for o in result.outcomes] == ["done", "done", "done", "failed"]
    assert "truncated" in (result.outcomes[3].error or "")
    local = summary_of(local_run["out"])
    for o in result.outcomes[:3]:
        assert assert_same_results(campaign.out_dir / o.name / "localized.mcap", local_run["out"] / o.name / "localized.mcap") == 8
        assert o.counts == local[o.name]["counts"] and o.recall == local[o.name]["recall"]
        # a Ray worker names its node (one raylet here): where the work ran is in the summary
        assert len(o.nodes) == 1 and o.nodes[0].startswith(f"{socket.gethostname()}/ray:")
    assert summary_of(campaign.out_dir)["m0"]["status"] == "done"


def test_ray_chunked_equals_local_whole(
    ray_instance: Any, local_run: dict[str, Any], missions: list[Any], corrupt_mission: Path, recipe_file: Path
) -> None:
    path = _campaign(local_run, missions, corrupt_mission, recipe_file, "ray-chunked")
    with contextlib.redirect_stdout(io.StringIO()) as stdout:
        rc = main(["batch", str(path), "--executor", "ray", "--chunk-frames", "3", "-q"])
    assert rc == 1 and "| bad | failed |" in stdout.getvalue()
    out = path.parent / "ray-chunked"
    chunked = summary_of(out)
    assert [chunked[n]["chunks"] for n in ("m0", "m1", "m2")] == [3, 3, 3]
    for name in ("m0", "m1", "m2"):
        assert chunked[name]["status"] == "done"
        assert assert_same_results(out / name / "localized.mcap", local_run["out"] / name / "localized.mcap") == 8
    moved = sum(chunked[n]["counts"]["temporal"] + chunked[n]["counts"]["refined"] for n in ("m0", "m1", "m2"))
    assert moved > 0  # frames localized by the sequential part, across chunk boundaries


def test_ray_retries_a_lost_worker_but_not_an_error(ray_instance: Any, tmp_path: Path) -> None:
    executor = RayExecutor(ExecutorConfig(max_retries=1))

    def dies_once(marker: str) -> str:
        import os

        if not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(1)  # the worker process dies mid-task
        return "second attempt"

    def raises(counter: str) -> None:
        with open(counter, "a") as f:
            f.write("x")
        raise BatchError("bad input")

    assert ray_instance.get(executor.remote(dies_once).remote(str(tmp_path / "died"))) == "second attempt"
    with pytest.raises(Exception, match="bad input"):
        ray_instance.get(executor.remote(raises).remote(str(tmp_path / "count")))
    assert (tmp_path / "count").read_text() == "x"  # one attempt only
    executor.close()  # the instance is the fixture's: not shut down here
    assert ray_instance.is_initialized()
