"""What a run decided is said in one line per stage."""

from __future__ import annotations

from types import SimpleNamespace

from logproc.localization.decisions import run_decisions
from logproc.recipes import load_recipe


def _loc(recipe_name: str, **fields: object) -> SimpleNamespace:
    recipe = load_recipe(recipe_name)
    base: dict[str, object] = {"recipe": recipe, "ground": None, "ground_missing_why": "", "enhancer": None, "variants": [0]}
    return SimpleNamespace(**(base | fields))


def test_flat_map_turns_the_plane_stage_on_and_says_why() -> None:
    loc = _loc("full", ground=SimpleNamespace(inlier_fraction=0.52))
    out = run_decisions(loc, has_imu=True)  # type: ignore[arg-type]
    assert out["plane"].startswith("on (auto): the map is flat (52% of its points")
    assert out["imu"].startswith("on: the IMU orients the plane stage's search with gravity")
    assert run_decisions(loc, has_imu=False)["imu"] == "off: the mission has no IMU"  # type: ignore[arg-type]


def test_a_map_that_is_not_flat_says_so() -> None:
    why = "the map is not flat (fewer than 35% of its points on one plane)"
    out = run_decisions(_loc("full", ground_missing_why=why), has_imu=True)  # type: ignore[arg-type]
    assert out["plane"] == f"off: {why}"
    assert out["imu"] == "on: the IMU judges the rotations between poses"  # the gyro needs no flat ground
    vanilla = run_decisions(_loc("vanilla"), has_imu=False)  # type: ignore[arg-type]
    assert vanilla["plane"].startswith("off: the recipe") and vanilla["tracking"].startswith("off:")
    assert vanilla["rotations"] == "off: upright frames only"
    turned = run_decisions(_loc("planetary", variants=[0, 90, 180, 270]), has_imu=False)  # type: ignore[arg-type]
    assert turned["rotations"].startswith("on: copies turned by 90, 180, 270 deg")
    assert vanilla["consensus"] == "off: every pose is kept"
    assert vanilla["imu"] == "off: no stage uses it (the mission has no IMU)" and vanilla["gyro"].startswith("off: the recipe")


def test_pose_consensus_says_what_it_judges_and_how_far_it_looks() -> None:
    from dataclasses import replace

    loc = _loc("vanilla")
    recipe = loc.recipe
    loc.recipe = replace(recipe, consensus=replace(recipe.consensus, anchors_reach=10))
    said = run_decisions(loc, has_imu=False)["consensus"]  # type: ignore[arg-type]
    assert said.startswith("on: a run of at most 4 poses that breaks the motion") and "anchors within 10 frames" in said and "every pose" not in said
    loc.recipe = replace(recipe, consensus=replace(recipe.consensus, final_reach=8, stretches=False))
    said = run_decisions(loc, has_imu=False)["consensus"]  # type: ignore[arg-type]
    assert "every pose within 8 frames at the end" in said and "stretches" not in said
    loc.recipe = replace(recipe, consensus=replace(recipe.consensus, final_reach=8, stretches=True))
    assert "two longer stretches within 8 frames that contradict each other" in run_decisions(loc, has_imu=False)["consensus"]  # type: ignore[arg-type]


def test_the_gravity_check_runs_on_a_flat_map_with_an_imu_and_says_why_not_elsewhere() -> None:
    flat = _loc("default", ground=SimpleNamespace(inlier_fraction=0.8))
    said = run_decisions(flat, has_imu=True)  # type: ignore[arg-type]
    assert said["gravity"].startswith("on: a pose whose up leans more than 10 deg") and "ground plane's normal" in said["gravity"]
    assert said["imu"] == (
        "on: the IMU orients the plane stage's search with gravity, judges every pose's tilt, levels the poses kept, "
        "judges the rotations between poses"
    )
    assert said["gyro"].startswith("on: a pose whose rotation to the poses within 30 frames differs from the gyro's by more than 8 deg")
    assumed = run_decisions(flat, has_imu=True, imu_axes_known=False)  # type: ignore[arg-type]
    assert assumed["gravity"] == assumed["gyro"] == "off: the IMU's axes in the camera's are not known (pass --imu-extrinsic FILE with imu_from_cam)"
    assert run_decisions(flat, has_imu=False)["gravity"] == "off: the mission has no IMU"  # type: ignore[arg-type]
    rough = run_decisions(_loc("default", ground_missing_why="the map is not flat"), has_imu=True)  # type: ignore[arg-type]
    assert rough["gravity"].startswith("off: the map is not flat") and rough["gyro"].startswith("on:")
    baseline = run_decisions(_loc("vanilla", ground=SimpleNamespace(inlier_fraction=0.8)), has_imu=True)  # type: ignore[arg-type]
    assert baseline["gravity"] == "off: the recipe judges no pose against gravity"
    assert baseline["gyro"] == "off: the recipe judges no pose against the gyro"


def test_levelling_by_gravity_is_said_where_the_tilt_is_judged() -> None:
    from dataclasses import replace

    flat = _loc("default", ground=SimpleNamespace(inlier_fraction=0.8))
    recipe = flat.recipe
    flat.recipe = replace(recipe, imu=replace(recipe.imu, level_sigma_deg=1.5))
    said = run_decisions(flat, has_imu=True)  # type: ignore[arg-type]
    assert "anchors, temporal and refined poses kept are levelled: fused with the IMU's up as a 1.5 deg prior" in said["gravity"]
    assert said["imu"].endswith("judges every pose's tilt, levels the poses kept, judges the rotations between poses")
    flat.recipe = replace(recipe, imu=replace(recipe.imu, level_sigma_deg=0.0))
    unlevelled = run_decisions(flat, has_imu=True)  # type: ignore[arg-type]
    assert "levelled" not in unlevelled["gravity"] and "levels" not in unlevelled["imu"]


def test_densified_anchors_are_said_with_their_map_frames_radius_and_gate() -> None:
    assert run_decisions(_loc("default"), has_imu=False)["densify"] == (  # type: ignore[arg-type]
        "on: each anchor's pose is estimated again with the points of the 12 map frames nearest it, "
        "matched by projection within 10 px, and kept within the anchor's covariance "
        "(squared Mahalanobis distance <= 22.5)"
    )
    assert run_decisions(_loc("vanilla"), has_imu=False)["densify"].startswith("off:")  # type: ignore[arg-type]
