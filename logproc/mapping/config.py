"""The map build's settings: a recipe's ``[map]`` table."""

from __future__ import annotations

from dataclasses import dataclass

from logproc.validate import check_ranges


@dataclass(frozen=True)
class MapConfig:
    #: matcher for the map's pairs: the known poses verify every match (epipolar), so the
    #: fast mutual nearest neighbour is enough here; "auto" uses [matching].matcher
    matcher: str = "auto"
    neighbours: int = 50  # temporal neighbours matched per map frame (paper: 50)
    covisible_pairs: int = 10  # extra pairs per frame chosen from the known poses (revisits)
    max_epipolar_error_px: float = 4.0
    min_track_length: int = 2
    max_reprojection_error_px: float = 4.0
    min_triangulation_angle_deg: float = 1.5
    #: keep the map frames' (enhanced) images in ``images/``: the plane stage renders them
    keep_images: bool = False

    def __post_init__(self) -> None:
        check_ranges(
            self,
            positive=("neighbours", "max_epipolar_error_px", "min_track_length", "max_reprojection_error_px"),
            non_negative=("covisible_pairs", "min_triangulation_angle_deg"),
        )
