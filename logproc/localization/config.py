"""Localization's settings, one dataclass per stage; a recipe's ``[global_match]``,
``[temporal]``, ``[refine]``, ``[consensus]``, ``[imu]`` and ``[plane]`` tables are these."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from logproc.validate import check_choices, check_ranges


@dataclass(frozen=True)
class GlobalMatchConfig:
    min_inliers: int = 50  # s: frames with at least this many PnP inliers become anchors
    ransac_max_error_px: float = 12.0
    min_inlier_ratio: float = 0.0
    match_batch: int = 0  # retrieved frames matched per step (0: all at once)
    early_stop_inliers: int = 0  # stop matching once a pose has this many inliers (0: never)
    #: give up on a frame once its matched map frames gave fewer 2D-3D links than this per
    #: frame on average (0: never): at that rate all retrieved frames together could not
    #: give ``min_inliers`` links, let alone inliers (checked after each batch)
    min_links_per_frame: float = 0.0
    #: PnP per group of retrieved frames that share map points, best group wins (hloc's
    #: covisibility clustering): wrong retrievals on repetitive ground do not mix in
    covisibility_clustering: bool = False
    #: after this many frames in a row that nothing localized, only every ``lost_stride``-th
    #: frame is globally matched until one localizes (0: every frame is)
    lost_after: int = 0
    lost_stride: int = 4
    #: the map frames that gave the most inliers to the frame before (when it localized) are
    #: matched first, this many of them, then the retrieved ones: missions are sequences, so
    #: the early stop comes sooner (0: retrieval's order only; a chunk of a chunked batch
    #: mission starts without one)
    prior_frames: int = 0
    #: which keypoints of a map frame the query is matched with: ``all``, or ``triangulated``
    #: (those with a 3-D point: the only ones a 2D-3D link can use)
    map_keypoints: Literal["all", "triangulated"] = "all"
    #: an anchor's pose is estimated again with the points of this many map frames nearest
    #: it, projected and matched by descriptor within ``densify_radius_px`` (0: not done; see
    #: :mod:`logproc.localization.densify`)
    densify_frames: int = 0
    densify_radius_px: float = 6.0
    #: the re-estimated pose is kept only within this squared Mahalanobis distance of the
    #: anchor's pose under the anchor's covariance (6 DoF; 22.5 is the chi-square 99.9 % bound)
    densify_max_mahalanobis2: float = 22.5

    def __post_init__(self) -> None:
        check_choices(self)
        check_ranges(
            self, positive=("min_inliers", "ransac_max_error_px", "lost_stride", "densify_radius_px",
                      "densify_max_mahalanobis2"),
            non_negative=("densify_frames", "match_batch", "early_stop_inliers", "min_links_per_frame", "lost_after", "prior_frames"),
            fraction=("min_inlier_ratio",),
        )


@dataclass(frozen=True)
class ConsensusConfig:
    """Poses judged against the poses of the frames around them in time
    (:func:`logproc.localization.motion.outlier_poses`): a short run that breaks the motion
    the frames around it keep is dropped (aliasing: a turned or shifted copy of the right
    place gives confident, wrong poses), its frames failed, stage ``consensus``."""

    #: anchors judged against the anchors at most this many frames away, before the
    #: whole-mission stages build on them (0: not judged)
    anchors_reach: int = 0
    #: every pose judged against the poses at most this many frames away once the stages
    #: are done (0: not judged)
    final_reach: int = 0
    #: two poses agree when their camera centres differ by at most the typical motion over
    #: their gap plus this many typical steps (or ``min_shift`` x the distance to the linked
    #: points, the neighbours' for a pose without links, when more), and their rotations by
    #: the typical turn plus ``max_turn_deg``
    max_steps: float = 4.0
    min_shift: float = 0.1
    max_turn_deg: float = 10.0
    #: the longest run of frames that can be dropped (a longer one is taken for the motion)
    max_run: int = 4
    #: at the end, of two longer stretches within ``final_reach`` frames that contradict each
    #: other, the one the poses around them or (else) the anchors' inliers side against is dropped
    #: (:func:`logproc.localization.motion.conflicting_stretches`)
    stretches: bool = False

    def __post_init__(self) -> None:
        check_ranges(
            self, positive=("max_steps", "max_turn_deg", "max_run"),
            non_negative=("anchors_reach", "final_reach", "min_shift"),
        )


@dataclass(frozen=True)
class ImuCheckConfig:
    """Poses judged against the mission's IMU (:mod:`logproc.localization.imu_checks`), the
    frames of those dropped failed: stage ``gravity`` for a pose whose up leans from the IMU's
    (a repetitive floor matched from a wrong height and tilt; the map's up comes from the
    anchors near its ground plane's normal, so maps that are not flat are not judged), stage
    ``gyro`` for one whose rotation the gyro contradicts against most poses around it (a
    turned copy of the right place). Anchors before the whole-mission stages, every pose at
    the end; only where the IMU's axes in the camera's are known."""

    #: the largest lean from the IMU's up (0: not judged)
    max_tilt_deg: float = 0.0
    #: the map's up: the largest group of anchors whose world-up (their pose turning the IMU's
    #: up) agrees within ``max_tilt_deg``, among those within this of the ground plane's normal
    #: (none: not judged)
    max_slope_deg: float = 15.0
    #: the IMU's up at a frame: its specific force averaged over this many seconds either
    #: side, each sample turned into the frame's axes by the gyro (accelerations average out)
    up_window_s: float = 4.0
    #: a frame whose window holds less than this many seconds of samples is not judged
    min_up_span_s: float = 2.0
    #: two poses agree when the rotation between them is within this of the gyro's (0: not
    #: judged); a pose that disagrees with more of the poses within ``gyro_reach`` frames than
    #: agree is dropped, the most contradicted first
    max_gyro_deg: float = 0.0
    gyro_reach: int = 30
    #: at the end, every anchor, temporal and refined pose the checks kept fused with the IMU's
    #: up as a prior on its tilt of this standard deviation (0: not levelled; see
    #: :mod:`logproc.localization.levelling`; not the plane stage's poses: its adjustment fixes
    #: their tilt with the mission's own matches and the gyro)
    level_sigma_deg: float = 0.0

    def __post_init__(self) -> None:
        check_ranges(
            self, positive=("up_window_s", "gyro_reach"),
            non_negative=("max_tilt_deg", "max_slope_deg", "max_gyro_deg", "min_up_span_s", "level_sigma_deg"),
        )


@dataclass(frozen=True)
class TemporalConfig:
    enabled: bool = True
    window: int = 30  # L
    iterations: int = 10
    max_anchors: int = 6  # nearest anchors in the window matched per frame
    map_frames: int = 3  # map frames that support the window's anchors, matched too
    #: anchors with fewer inliers than this are re-estimated with the links of their
    #: window's anchors added to their own, kept when more links agree (0: off)
    reinforce_below: int = 0

    def __post_init__(self) -> None:
        check_ranges(
            self, positive=("window",), non_negative=("iterations", "max_anchors", "map_frames", "reinforce_below")
        )


@dataclass(frozen=True)
class TrackingConfig:
    """Frames after a localized one are first tracked: their pose predicted from the frames
    before, the map points near the prediction matched directly (see
    :mod:`logproc.localization.tracking`); global matching only where tracking fails."""

    enabled: bool = False
    #: matcher: the image matcher against the map frames that saw what the previous frames
    #: saw; projection: map points projected from the prediction, matched by descriptor
    method: Literal["matcher", "projection"] = "matcher"
    match_frames: int = 2  # map frames the matcher tries, one at a time
    #: the matcher stops at a pose with this many inliers; below, the next frame's links join
    confident_inliers: int = 150
    #: a tracked pose needs this many inliers (more than an anchor's ``s``: one or two map
    #: frames give fewer links, and a pose from few of them can be a confident mistake);
    #: fewer, and the frame goes to global matching
    min_inliers: int = 100
    map_frames: int = 6  # map frames nearest the prediction (candidates; projection: all used)
    radius_px: float = 24.0  # search radius around each projected point, x3 per retry
    attempts: int = 2
    #: rounds of matching again around the new pose within this radius (and RANSAC threshold)
    refine_rounds: int = 2
    refine_radius_px: float = 6.0
    min_similarity: float = 0.7  # cosine similarity of keypoint and point descriptors
    ratio: float = 0.9  # Lowe's ratio on cosine distances
    max_gap: int = 3  # localized frames at most this far back give the prediction
    #: a tracked pose must stay within this of the prediction: rotation, and translation as a
    #: fraction of the median distance to the matched points
    max_rotation_deg: float = 20.0
    max_translation: float = 0.3

    def __post_init__(self) -> None:
        check_choices(self)
        check_ranges(
            self, positive=("match_frames", "confident_inliers", "min_inliers", "map_frames", "radius_px", "attempts", "ratio", "max_gap", "max_rotation_deg",
                            "max_translation", "refine_radius_px"),
            non_negative=("refine_rounds",),
            fraction=("min_similarity",),
        )


@dataclass(frozen=True)
class RefineConfig:
    enabled: bool = True
    min_inliers: int = 15
    bundle_adjust: bool = True

    def __post_init__(self) -> None:
        check_ranges(self, positive=("min_inliers",))


@dataclass(frozen=True)
class PlaneConfig:
    """Ortho-rectified matching over flat ground (see :mod:`logproc.localization.plane.stage`)."""

    #: off | auto (when the map is flat and frames are left after global matching) | on
    mode: Literal["off", "auto", "on"] = "off"
    #: the map is flat when this share of its points lie within ``tolerance`` of one plane
    min_plane_fraction: float = 0.35
    tolerance: float = 0.03  # x median camera height above the plane
    #: ortho resolution: metres per pixel = this x median map camera height / focal length
    resolution: float = 3.0
    max_ortho_px: int = 768  # longest side of an ortho view (the resolution coarsens beyond)
    max_incidence_deg: float = 78.0  # ground seen more obliquely than this is not rendered
    map_frames: int = 5  # map frames rendered and matched per pose guess
    #: match those map frames this many at a time (0: all at once) and stop once a pose has
    #: ``early_stop_inliers`` inliers
    match_batch: int = 0
    early_stop_inliers: int = 100
    #: a pose found from a guess is matched again from itself (a better ortho view) only while
    #: it has fewer inliers than this (0: always, while it still moves)
    again_below_inliers: int = 0
    min_inliers: int = 50
    ransac_max_error_px: float = 6.0
    #: a tracked pose farther than this from its guess is a jump (aliasing), not a pose
    max_jump_height: float = 0.5  # x camera height
    max_jump_deg: float = 20.0
    max_gap: int = 5  # failed frames a track coasts over (constant velocity)
    #: where the search with no prior takes "up" from: the IMU's mean specific force (its
    #: axes taken as the camera's optical axes), or nowhere (tracking from anchors only)
    gravity: Literal["imu", "none"] = "imu"
    search_frames: int = 24  # most frames searched with no prior per mission
    search_stride: int = 4  # searched frames are at least this far apart
    search_candidates: int = 3  # best similarity hypotheses refined per searched frame
    #: adjust all poses jointly with matches between mission frames up to ``adjust_gap``
    #: apart (ground points on the plane), adding failed frames those matches localize
    adjust: bool = True
    adjust_gap: int = 1
    #: the mission frames are smoothed by a Gaussian of this sigma (px) before they are matched
    #: with each other for the adjustment (0: not): their noise starves the matcher more than
    #: the loss of detail does
    adjust_blur_sigma: float = 0.0
    #: the gyro's rotation between consecutive frames, as a prior of this standard deviation
    #: in the adjustment (0: not used)
    gyro_sigma_deg: float = 0.02
    #: when the checks at the end drop poses, run the stage again on the frames then failed
    #: (and the checks after it): it ran while those frames still had their wrong poses
    retry_dropped: bool = False

    def __post_init__(self) -> None:
        check_choices(self)
        check_ranges(
            self,
            positive=("tolerance", "resolution", "max_ortho_px", "max_incidence_deg", "map_frames", "min_inliers",
                      "ransac_max_error_px", "max_jump_height", "max_jump_deg", "search_stride", "adjust_gap"),
            non_negative=("max_gap", "search_frames", "search_candidates", "gyro_sigma_deg", "match_batch",
                          "early_stop_inliers", "again_below_inliers", "adjust_blur_sigma"),
            fraction=("min_plane_fraction",),
        )
