"""The plane stage over a mission: tracks from localized frames, search where they do not reach,
then the joint adjustment."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.enhance.apply import GaussianBlurEnhancer
from logproc.geometry import (
    FloatArray,
    Pose,
    rotation_error_deg,
    translation_error,
)
from logproc.localization.imu import ImuAtFrames
from logproc.localization.plane.adjust import (
    MapLinks,
    RelativeRotation,
    adjust_on_plane,
    match_neighbours,
    pair_inliers,
)
from logproc.localization.plane.localizer import PlaneFix, PlaneLocalizer
from logproc.localization.plane.ortho import align_up, pinhole, undistorted
from logproc.localization.state import FrameState, QueryFrame
from logproc.records import LocalizationStatus

Image = NDArray[np.uint8]


def _predict(frames: Sequence[QueryFrame], known: Sequence[tuple[int, Pose]], i: int) -> Pose:
    """Constant-velocity guess for frame i from the two nearest known (frame index,
    cam_from_world), nearest first; the rotation is the nearest one's (gravity corrects it)."""
    j, pose_j = known[0]
    if len(known) < 2 or frames[known[1][0]].stamp_ns == frames[j].stamp_ns:
        return pose_j
    k, pose_k = known[1]
    t_i, t_j, t_k = frames[i].stamp_ns, frames[j].stamp_ns, frames[k].stamp_ns
    alpha = (t_i - t_j) / (t_j - t_k)
    wj, wk = pose_j.inverse(), pose_k.inverse()
    return Pose(wj.rotation, wj.translation + alpha * (wj.translation - wk.translation)).inverse()


def _near_known(states: Sequence[FrameState], i: int, step: int, reach: int) -> list[tuple[int, Pose]]:
    """Up to two localized frames (index, cam_from_world) on one side of i (``step`` +1:
    before it, -1: after it), nearest first, within ``reach`` frames."""
    out: list[tuple[int, Pose]] = []
    for j in range(i - step, i - step * (reach + 1), -step):
        pose = states[j].cam_from_world if 0 <= j < len(states) and states[j].localized else None
        if pose is not None:
            out.append((j, pose))
            if len(out) == 2:
                break
    return out


class _Stage:
    """State of one run of :func:`plane_localize`."""

    def __init__(self, frames: Sequence[QueryFrame], states: list[FrameState], images: Callable[[int], Image],
                 imu: ImuAtFrames, localizer: PlaneLocalizer,
                 on_frame: Callable[[int, int], None] | None) -> None:
        self.frames, self.states, self.images, self.imu = frames, states, images, imu
        self.localizer, self.on_frame = localizer, on_frame
        self.cfg, self.plane = localizer.config, localizer.plane
        self.counts = {
            "tracked": 0, "searched": 0, "search_hits": 0, "search_pending": 0, "attempts": 0,
            "adjust_pairs": 0, "adjusted": 0, "adjust_added": 0,
        }
        self.attempted: set[tuple[int, int]] = set()  # (frame, the localized frame it was tried from)
        self.searched: set[int] = set()
        self.pending: dict[int, PlaneFix] = {}  # search hits not confirmed (yet)
        self.links: dict[int, MapLinks] = {}  # map links of the frames localized here

    def accept(self, i: int, est: PlaneFix, status: LocalizationStatus) -> None:
        self.states[i] = FrameState(
            status=status, stage="plane", cam_from_world=est.cam_from_world,
            num_inliers=est.num_inliers, num_matches=est.estimate.num_matches,
        )
        self.links[i] = MapLinks(est.points_xy, est.points_xyz)

    def predict(self, known: Sequence[tuple[int, Pose]], i: int) -> Pose:
        """Constant velocity for the centre; the rotation turned by the gyro since the nearest
        known frame, then levelled by gravity."""
        guess = _predict(self.frames, known, i)
        j = known[0][0]
        att_i, att_j = self.imu.attitude[i], self.imu.attitude[j]
        if att_i is not None and att_j is not None:
            wc = guess.inverse()
            guess = Pose(wc.rotation @ att_j.T @ att_i, wc.translation).inverse()
        return self.with_gravity(guess, i)

    def with_gravity(self, guess: Pose, i: int) -> Pose:
        up = self.imu.up[i] if i < len(self.imu.up) else None
        if up is None:
            return guess
        wc = guess.inverse()
        return Pose(align_up(wc.rotation, np.asarray(up), self.plane.normal_xyz), wc.translation).inverse()

    def jumped(self, est: PlaneFix, guess: Pose, max_move: float, max_deg: float) -> bool:
        world_from_guess = guess.inverse()
        return (
            translation_error(est.world_from_cam, world_from_guess) > max_move
            or rotation_error_deg(est.world_from_cam, world_from_guess) > max_deg
        )

    def try_frame(self, i: int, guess: Pose) -> PlaneFix | None:
        self.counts["attempts"] += 1
        est = self.localizer.localize(self.images(i), self.frames[i].camera, guess)
        if self.on_frame is not None:
            self.on_frame(i, int(est is not None))
        return est

    def track(self) -> int:
        """One forward and one backward sweep: each failed frame tried from its nearest
        localized frame on that side (coasting over up to ``max_gap`` failures)."""
        cfg, n, added = self.cfg, len(self.states), 0
        for step, order in ((1, range(n)), (-1, range(n - 1, -1, -1))):
            for i in order:
                if self.states[i].localized:
                    continue
                known = _near_known(self.states, i, step, cfg.max_gap + 4)
                if not known or abs(i - known[0][0]) > cfg.max_gap + 1:
                    continue
                key = (i, known[0][0])
                if key in self.attempted:
                    continue
                self.attempted.add(key)
                guess = self.predict(known, i)
                est = self.try_frame(i, guess)
                if est is not None and not self.jumped(
                    est, guess, cfg.max_jump_height * self.plane.camera_height, cfg.max_jump_deg
                ):
                    self.accept(i, est, LocalizationStatus.TEMPORAL)
                    added += 1
        return added

    def search(self) -> bool:
        """Search with no prior on failed frames far from localized ones until one hits."""
        cfg = self.cfg
        for i in _search_order(self.states, self.imu.up, cfg.search_stride, self.searched):
            if self.counts["searched"] >= cfg.search_frames:
                return False
            self.counts["searched"] += 1
            self.searched.add(i)
            up = self.imu.up[i]
            assert up is not None
            for guess in self.localizer.search(self.images(i), self.frames[i].camera, up):
                est = self.localizer.localize(self.images(i), self.frames[i].camera, self.with_gravity(guess, i), passes=3)
                if est is not None and self.confirmed(i, est):
                    self.counts["search_hits"] += 1
                    return True
        return False

    def confirmed(self, i: int, est: PlaneFix) -> bool:
        """Whether a search hit stands: on repeating ground a hit one period off can gather
        enough inliers, but it rarely has twice the threshold, a neighbour that tracks from
        it, or another hit nearby in time that agrees with it."""
        cfg = self.cfg
        self.accept(i, est, LocalizationStatus.ANCHOR)
        if est.num_inliers >= 2 * cfg.min_inliers:
            return True
        for k in (i + 1, i - 1):
            if not 0 <= k < len(self.states) or self.states[k].localized:
                continue
            guess = self.predict([(i, est.cam_from_world)], k)
            found = self.try_frame(k, guess)
            if found is not None and not self.jumped(
                found, guess, cfg.max_jump_height * self.plane.camera_height, cfg.max_jump_deg
            ):
                self.accept(k, found, LocalizationStatus.TEMPORAL)
                self.counts["tracked"] += 1
                return True
        step = self._typical_step()
        for j, other in list(self.pending.items()):
            gap = abs(i - j)
            if gap <= cfg.max_gap + 1 and not self.jumped(
                other, est.cam_from_world, 2 * step * gap + 0.05 * self.plane.camera_height, cfg.max_jump_deg
            ):
                self.accept(j, self.pending.pop(j), LocalizationStatus.ANCHOR)
                self.counts["search_hits"] += 1
                return True
        self.states[i] = FrameState(best_failed_inliers=est.num_inliers)
        self.links.pop(i, None)
        self.pending[i] = est
        self.counts["search_pending"] += 1
        return False

    def adjust(self, on_frame: Callable[[int], None] | None = None) -> None:
        """Adjust every localized pose jointly with the mission's own matches, and add the
        failed frames near them that those matches localize (see :mod:`plane_adjust`).
        ``on_frame(total)`` is called after each frame's features are matched."""
        cfg, states = self.cfg, self.states
        poses: dict[int, Pose] = {}
        links: dict[int, MapLinks] = {}
        for i, s in enumerate(states):
            if s.localized and s.cam_from_world is not None:
                poses[i] = s.cam_from_world
                links[i] = self.links.get(i) or MapLinks(self.frames[i].camera.undistort_points(s.link_xy), s.link_xyz)
        if not poses:
            return
        for i in range(len(states)):
            if i in poses:
                continue
            for step in (1, -1):
                known = _near_known(states, i, step, cfg.max_gap + 4)
                if known and abs(i - known[0][0]) <= cfg.max_gap + 1:
                    poses[i] = self.predict(known, i)
                    break
        cameras = {i: pinhole(self.frames[i].camera) for i in poses}
        blur = GaussianBlurEnhancer(cfg.adjust_blur_sigma) if cfg.adjust_blur_sigma > 0 else None

        def image(i: int) -> Image:
            undistorted_image = undistorted(self.images(i), self.frames[i].camera)
            return undistorted_image if blur is None else blur.enhance(undistorted_image)

        pairs = match_neighbours(
            sorted(poses), image, cameras, self.localizer.extractor, self.localizer.matcher, gap=cfg.adjust_gap,
            on_frame=None if on_frame is None else (lambda i: on_frame(len(poses))),
        )
        linked = {p.a for p in pairs} | {p.b for p in pairs} | {i for i in links if len(links[i].points_xy)}
        order = sorted(linked)
        attitude = self.imu.attitude
        relative = [
            RelativeRotation(a, b, att_b.T @ att_a)
            for a, b in itertools.pairwise(order)
            if b - a <= cfg.adjust_gap and a < len(attitude) and b < len(attitude)
            and (att_a := attitude[a]) is not None and (att_b := attitude[b]) is not None
        ] if cfg.gyro_sigma_deg > 0 else []
        fits = adjust_on_plane(
            self.plane.normal_xyz, self.plane.origin_xyz, {i: poses[i] for i in order}, cameras, links, pairs,
            relative=relative, rotation_px_per_rad=1.0 / np.radians(cfg.gyro_sigma_deg) if relative else 0.0,
            gap=cfg.adjust_gap, inlier_px=cfg.ransac_max_error_px,
        )
        self.counts["adjust_pairs"] = len(pairs)
        accepted: dict[int, Pose] = {}
        for i, fit in fits.items():
            if states[i].localized and fit.num_inliers >= cfg.min_inliers:
                accepted[i] = fit.cam_from_world
        # a failed frame joins when min_inliers of its matches with an accepted neighbour agree
        # with both poses; frames it joins through are themselves accepted, so a chain grows
        # only outward from frames the map localized
        support = pair_inliers(
            self.plane.normal_xyz, self.plane.origin_xyz, {i: f.cam_from_world for i, f in fits.items()},
            cameras, pairs, inlier_px=cfg.ransac_max_error_px,
        )
        added: dict[int, int] = {}
        while True:
            grown = False
            for p, count in zip(pairs, support, strict=True):
                for new, old in ((p.a, p.b), (p.b, p.a)):
                    if new not in fits or new in accepted or states[new].localized or old not in accepted:
                        continue
                    if count >= cfg.min_inliers:
                        accepted[new] = fits[new].cam_from_world
                        added[new] = count
                        grown = True
            if not grown:
                break
        for i, pose in accepted.items():
            if i in added:
                states[i] = FrameState(
                    status=LocalizationStatus.REFINED, stage="plane", cam_from_world=pose,
                    num_inliers=fits[i].num_inliers, num_matches=fits[i].num_links,
                )
            else:
                states[i].cam_from_world = pose
        self.counts["adjusted"] += len(accepted) - len(added)
        self.counts["adjust_added"] += len(added)

    def _typical_step(self) -> float:
        """Median distance between the centres of consecutive localized frames."""
        centres = [
            (i, s.cam_from_world.inverse().translation)
            for i, s in enumerate(self.states) if s.localized and s.cam_from_world is not None
        ]
        steps = [np.linalg.norm(b - a) for (i, a), (j, b) in itertools.pairwise(centres) if j == i + 1]
        return float(np.median(steps)) if steps else self.plane.camera_height


def plane_localize(
    frames: Sequence[QueryFrame],
    states: list[FrameState],
    images: Callable[[int], Image],
    imu: ImuAtFrames,
    localizer: PlaneLocalizer,
    *,
    on_frame: Callable[[int, int], None] | None = None,
    on_adjust_frame: Callable[[int], None] | None = None,
) -> dict[str, int]:
    """Localize the frames left failed (in place on ``states``): track outward from every
    localized frame, search with no prior where tracks do not reach; then adjust all poses
    with the mission's own matches and the gyro (``[plane] adjust``). Returns counts.
    ``on_frame(i, added)`` is called after each try, ``on_adjust_frame(total)`` after each of
    the adjustment's ``total`` frames is matched."""
    stage = _Stage(frames, states, images, imu, localizer, on_frame)
    cfg = localizer.config
    while True:
        while added := stage.track():
            stage.counts["tracked"] += added
        if all(s.localized for s in states) or cfg.gravity == "none" or not stage.search():
            break
    if cfg.adjust:
        stage.adjust(on_adjust_frame)
    return stage.counts


def _search_order(
    states: Sequence[FrameState], up_cam: Sequence[FloatArray | None], stride: int, skip: set[int]
) -> list[int]:
    """Failed frames with gravity (not in ``skip``), farthest from any localized frame first,
    at least ``stride`` apart."""
    n = len(states)
    localized = np.array([i for i, s in enumerate(states) if s.localized], dtype=np.int64)
    candidates = np.array(
        [i for i in range(n) if not states[i].localized and i not in skip and i < len(up_cam) and up_cam[i] is not None],
        dtype=np.int64,
    )
    if not len(candidates):
        return []
    if len(localized):
        pos = np.clip(np.searchsorted(localized, candidates), 1, len(localized)) - 1
        nxt = np.clip(pos + 1, 0, len(localized) - 1)
        distance = np.minimum(np.abs(candidates - localized[pos]), np.abs(candidates - localized[nxt]))
    else:
        distance = np.full(len(candidates), n)
    chosen: list[int] = []
    for i in candidates[np.lexsort((candidates, -distance))]:
        if all(abs(int(i) - j) >= stride for j in chosen):
            chosen.append(int(i))
    return chosen
