"""The plane stage as the localize run calls it: whether the map's ground allows it, what it
needs beyond features (each frame's kept image, the IMU at each frame), and one call that
runs it on the frames still failed."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from logproc.errors import LocalizationError
from logproc.frontend.lru import LruLoader
from logproc.io.image_files import load_image
from logproc.localization.config import PlaneConfig
from logproc.localization.imu import ImuAtFrames
from logproc.localization.plane.ground import GroundPlane, fit_ground_plane
from logproc.localization.plane.localizer import PlaneLocalizer
from logproc.localization.plane.track import plane_localize
from logproc.localization.state import FrameState, QueryFrame
from logproc.mapping.store import Map
from logproc.progress import Progress

if TYPE_CHECKING:
    from logproc.localization.localizer import Localizer


def kept_images_dir(feature_file: Path) -> Path:
    """Where localization keeps the mission's (enhanced) images for the plane stage."""
    return feature_file.parent / "images"


def ground_of(the_map: Map, config: PlaneConfig, seed: int = 0) -> tuple[GroundPlane | None, str]:
    """The map's ground plane for the plane stage, or None and why it cannot run."""
    ground = fit_ground_plane(
        the_map.points_xyz, the_map.centres_xyz, tolerance=config.tolerance,
        min_fraction=config.min_plane_fraction, seed=seed,
    )
    if ground is None:
        return None, f"the map is not flat (fewer than {config.min_plane_fraction:.0%} of its points on one plane)"
    if not (the_map.directory / "images").is_dir():
        return None, "the map keeps no images: rebuild it with [map] keep_images = true"
    return ground, ""


@dataclass(frozen=True)
class PlaneInputs:
    """Each frame's kept image and what the IMU says at each frame (gravity, gyro attitude;
    None where there is no IMU)."""

    image_paths: list[Path]
    imu: ImuAtFrames


def plane_inputs_for(frames: Sequence[QueryFrame], feature_files: Sequence[Path], imu: ImuAtFrames) -> PlaneInputs:
    """The images kept beside each frame's feature cache, with the IMU at each frame."""
    paths = [kept_images_dir(f) / f"{q.name}.jpg" for q, f in zip(frames, feature_files, strict=True)]
    return PlaneInputs(paths, imu)


def plane_phase(
    loc: Localizer, frames: Sequence[QueryFrame], states: list[FrameState], inputs: PlaneInputs, *, quiet: bool
) -> dict[str, Any]:
    """The plane stage on the frames still failed (in place); what it did, for the metadata."""
    config = loc.recipe.plane
    the_map = loc.the_map
    info: dict[str, Any] = {"mode": config.mode}
    if all(s.localized for s in states):
        return {**info, "ran": False, "why": "every frame localized"}
    ground = loc.ground
    if ground is None:
        if config.mode == "on":
            raise LocalizationError(f"plane stage: {loc.ground_missing_why}", path=the_map.directory)
        return {**info, "ran": False, "why": loc.ground_missing_why}
    images_dir = the_map.directory / "images"
    localizer = PlaneLocalizer(
        ground,
        [f.world_from_cam.inverse() for f in the_map.frames],
        [f.camera for f in the_map.frames],
        LruLoader[int, NDArray[np.uint8]](lambda j: load_image(images_dir / the_map.frames[j].image_name), 16),
        loc.extractor,
        loc.matcher,
        config,
        seed=loc.recipe.seed,
    )
    images = LruLoader[int, NDArray[np.uint8]](lambda i: load_image(inputs.image_paths[i]), 8)
    with contextlib.ExitStack() as stack:
        progress = stack.enter_context(Progress("localize: plane", quiet=quiet, unit="tries"))
        adjusting: list[Progress] = []  # started when the adjustment starts (its rate and ETA)

        def on_adjust_frame(total: int) -> None:
            if not adjusting:
                progress.close()
                adjusting.append(stack.enter_context(Progress("localize: plane adjustment", total, quiet=quiet)))
            adjusting[0].advance()

        counts = plane_localize(
            frames, states, images, inputs.imu, localizer,
            on_frame=lambda i, added: progress.advance(note=f"{sum(s.localized for s in states)} localized"),
            on_adjust_frame=on_adjust_frame,
        )
    return {
        **info, "ran": True, **counts,
        "plane": {"normal_xyz": ground.normal_xyz.tolist(), "origin_xyz": ground.origin_xyz.tolist(),
                  "inlier_fraction": ground.inlier_fraction, "camera_height": ground.camera_height},
    }
