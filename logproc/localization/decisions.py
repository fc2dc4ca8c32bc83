"""What a localize run decided from the map and the mission, and why: the stages that run
and the inputs they lean on, as one line each for the output's ``logproc.decisions`` record."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from logproc.localization.localizer import Localizer


#: why the IMU checks are off when the IMU's axes in the camera's are assumed
AXES_UNKNOWN = "off: the IMU's axes in the camera's are not known (pass --imu-extrinsic FILE with imu_from_cam)"


def judges_gravity(loc: Localizer) -> bool:
    """Whether poses are judged against the IMU's gravity: the recipe asks for it and the map
    is flat (the map's up is sought near its ground plane's normal); a mission without IMU is
    then not judged."""
    return loc.recipe.imu.max_tilt_deg > 0 and loc.ground is not None


def run_decisions(loc: Localizer, *, has_imu: bool, imu_axes_known: bool = True) -> dict[str, str]:
    """stage or input -> ``"on: why"`` / ``"off: why"`` for this map, mission and recipe."""
    recipe = loc.recipe
    out: dict[str, str] = {}
    plane = recipe.plane
    if plane.mode == "off":
        out["plane"] = "off: the recipe turns the plane stage off"
    elif loc.ground is not None:
        out["plane"] = (
            f"on ({plane.mode}): the map is flat ({loc.ground.inlier_fraction:.0%} of its points within "
            f"{plane.tolerance:g} x camera height of one plane); runs on frames global matching left failed"
            + (", and again on those the checks at the end drop" if plane.retry_dropped else "")
        )
    else:
        out["plane"] = f"off: {loc.ground_missing_why}"
    checks = recipe.imu
    uses = [
        "orients the plane stage's search with gravity" if plane.mode != "off" and loc.ground is not None and plane.gravity == "imu" else "",
        "judges every pose's tilt" if judges_gravity(loc) else "",
        "levels the poses kept" if judges_gravity(loc) and checks.level_sigma_deg > 0 else "",
        "judges the rotations between poses" if checks.max_gyro_deg > 0 else "",
    ]
    if not any(uses):
        out["imu"] = "off: no stage uses it" + ("" if has_imu else " (the mission has no IMU)")
    else:
        out["imu"] = f"on: the IMU {', '.join(u for u in uses if u)}" if has_imu else "off: the mission has no IMU"
    out["gyro"] = (
        f"on: a pose whose rotation to the poses within {checks.gyro_reach} frames differs from the gyro's by more than "
        f"{checks.max_gyro_deg:g} deg for most of them is dropped"
        if checks.max_gyro_deg > 0 and has_imu and imu_axes_known
        else ("off: the recipe judges no pose against the gyro" if checks.max_gyro_deg <= 0
              else "off: the mission has no IMU" if not has_imu else AXES_UNKNOWN)
    )
    if checks.max_tilt_deg <= 0:
        out["gravity"] = "off: the recipe judges no pose against gravity"
    elif loc.ground is None:
        out["gravity"] = "off: the map is not flat or not judged flat, so it has no up to compare with"
    elif not has_imu:
        out["gravity"] = "off: the mission has no IMU"
    elif not imu_axes_known:
        out["gravity"] = AXES_UNKNOWN
    else:
        out["gravity"] = (
            f"on: a pose whose up leans more than {checks.max_tilt_deg:g} deg from the IMU's "
            f"(specific force over +-{checks.up_window_s:g} s, turned by the gyro) is dropped; "
            f"the map's up is the largest group of anchors that agree on it within {checks.max_slope_deg:g} deg "
            "of the ground plane's normal"
            + (
                f"; anchors, temporal and refined poses kept are levelled: fused with the IMU's up as a "
                f"{checks.level_sigma_deg:g} deg prior on their tilt, weighed against their own covariance"
                if checks.level_sigma_deg > 0 else ""
            )
        )
    enhance = recipe.enhance
    out["enhance"] = (
        "off: raw images" if loc.enhancer is None else f"on: {enhance.method} enhancement of map and mission images"
    )
    out["tracking"] = (
        f"on: {recipe.tracking.method} against the map frames that saw the previous frames; "
        "global matching where it fails"
        if recipe.tracking.enabled
        else "off: every frame is matched globally"
    )
    gm = recipe.global_match
    out["densify"] = (
        f"on: each anchor's pose is estimated again with the points of the {gm.densify_frames} map frames nearest it, "
        f"matched by projection within {gm.densify_radius_px:g} px, and kept within the anchor's covariance "
        f"(squared Mahalanobis distance <= {gm.densify_max_mahalanobis2:g})"
        if gm.densify_frames > 0
        else "off: anchors keep the pose of the map frames matched"
    )
    consensus = recipe.consensus
    judged = [
        f"anchors within {consensus.anchors_reach} frames before the whole-mission stages"
        if consensus.anchors_reach > 0 else "",
        f"every pose within {consensus.final_reach} frames at the end" if consensus.final_reach > 0 else "",
    ]
    out["consensus"] = (
        f"on: a run of at most {consensus.max_run} poses that breaks the motion the poses around it keep is dropped "
        f"({'; '.join(j for j in judged if j)})"
        + (
            f"; of two longer stretches within {consensus.final_reach} frames that contradict each other, "
            "the one the poses around them or (else) the anchors' inliers side against is dropped"
            if consensus.stretches and consensus.final_reach > 0 else ""
        )
        if any(judged)
        else "off: every pose is kept"
    )
    turned = [v for v in loc.variants if v != 0]
    out["rotations"] = (
        "off: upright frames only"
        if not turned
        else f"on: copies turned by {', '.join(map(str, turned))} deg"
        + (" for frames the upright one does not localize" if recipe.features.rotate_on_failure else "")
    )
    return out
