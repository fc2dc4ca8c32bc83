"""Joint adjustment of a mission's poses over flat ground.

Each pose of the plane stage comes from one frame's links to the map; where the map sees the
ground only obliquely those links are few, and they leave a rotation of the camera and a shift
trading against each other, so poses end up centimetres off; frames whose ground the map does
not show usefully get none. Consecutive mission frames, though, see the same ground from nearly
the same viewpoint and match densely. Every match between mission frames a and b is a ground
point seen twice, and since the ground is the plane its point needs no parameter: the ray of
a's pixel meets the plane at a point that b must see at b's pixel (a plane-induced transfer,
both ways). One robust least-squares problem over all poses then holds

* map links (pixel, fixed world point), the links each localized frame was found with;
* transfer residuals of the mission matches (frames up to ``gap`` apart, homography-verified;
  on repeating ground a pair can be a period off, which the Cauchy loss rejects when the map
  links and the other pairs disagree with it);
* optionally the gyro's rotation between consecutive frames, a quadratic prior;

so the map fixes the gauge, the mission matches tie neighbouring poses to each other and the
gyro separates rotation from shift. The caller decides which failed frames the solution adds
(:meth:`logproc.localization.plane.stage._Stage.adjust`, with :func:`pair_inliers`).

Pixels are those of the undistorted (pinhole) camera throughout.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from logproc.frontend.features import Extractor, Features
from logproc.frontend.matching import Matcher
from logproc.geometry import Camera, FloatArray, Pose

Image = NDArray[np.uint8]


@dataclass(frozen=True)
class MapLinks:
    """One frame's links to fixed world points: pixels ``points_xy`` (K, 2), points
    ``points_xyz`` (K, 3)."""

    points_xy: FloatArray
    points_xyz: FloatArray


@dataclass(frozen=True)
class PairMatches:
    """Verified matches between mission frames ``a`` and ``b``: pixels ``xy_a``, ``xy_b`` (M, 2)."""

    a: int
    b: int
    xy_a: FloatArray
    xy_b: FloatArray


@dataclass(frozen=True)
class RelativeRotation:
    """What the gyro says of frames ``a`` -> ``b``: ``b_from_a`` (3, 3) = R_cw(b) R_cw(a)^T."""

    a: int
    b: int
    b_from_a: FloatArray


@dataclass(frozen=True)
class FrameFit:
    """A frame after the adjustment: its pose, its links (map links + mission matches it is
    in) and how many of them agree with the pose (within ``inlier_px``)."""

    cam_from_world: Pose
    map_inliers: int
    mission_inliers: int
    num_links: int

    @property
    def num_inliers(self) -> int:
        return self.map_inliers + self.mission_inliers


def match_neighbours(
    indices: Sequence[int],
    images: Callable[[int], Image],
    cameras: Mapping[int, Camera],
    extractor: Extractor,
    matcher: Matcher,
    *,
    gap: int,
    homography_px: float = 4.0,
    min_matches: int = 15,
    on_frame: Callable[[int], None] | None = None,
) -> list[PairMatches]:
    """Match each frame of ``indices`` (sorted) with the next ones up to ``gap`` frames later;
    keep the matches a RANSAC homography (the ground is a plane) agrees with. Features are held
    for the last ``gap`` frames only, so memory does not grow with the mission."""
    import cv2

    kept: dict[int, tuple[Features, FloatArray]] = {}
    pairs: list[PairMatches] = []
    for i in indices:
        feats = extractor.extract(images(i))
        xy = cameras[i].undistort_points(feats.keypoints.astype(np.float64))
        kept = {j: v for j, v in kept.items() if i - j <= gap}
        earlier = sorted(kept)
        if earlier:
            found = matcher.match_many(feats, [kept[j][0] for j in earlier])
            for j, m in zip(earlier, found, strict=True):
                if len(m.indices) < min_matches:
                    continue
                xa, xb = kept[j][1][m.indices[:, 1]], xy[m.indices[:, 0]]
                _, mask = cv2.findHomography(xa, xb, cv2.USAC_MAGSAC, homography_px)
                if mask is None or int(mask.sum()) < min_matches:
                    continue
                ok = mask.ravel().astype(bool)
                pairs.append(PairMatches(j, i, xa[ok], xb[ok]))
        kept[i] = (feats, xy)
        if on_frame is not None:
            on_frame(i)
    return pairs


def _rotations(rotvecs: FloatArray) -> FloatArray:
    """Rodrigues for (F, 3) rotation vectors -> (F, 3, 3)."""
    theta = np.linalg.norm(rotvecs, axis=1)
    small = theta < 1e-12
    k = rotvecs / np.where(small, 1.0, theta)[:, None]
    kx = np.zeros((len(k), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx = kx - kx.transpose(0, 2, 1)
    s, c = np.sin(theta)[:, None, None], np.cos(theta)[:, None, None]
    return np.asarray(np.eye(3) + s * kx + (1 - c) * (kx @ kx), dtype=np.float64)


def adjust_on_plane(
    normal_xyz: FloatArray,
    origin_xyz: FloatArray,
    poses: Mapping[int, Pose],
    cameras: Mapping[int, Camera],
    links: Mapping[int, MapLinks],
    pairs: Sequence[PairMatches],
    *,
    relative: Sequence[RelativeRotation] = (),
    rotation_px_per_rad: float = 300.0,
    gap: int = 2,
    scale_px: float = 2.0,
    inlier_px: float = 4.0,
    iterations: int = 30,
    window: int = 120,
    margin: int = 10,
) -> dict[int, FrameFit]:
    """Adjust ``poses`` (cam_from_world, initial values) with the map links (fixed points)
    and the mission matches' plane transfers (frames up to ``gap`` apart in ``poses``' order).
    Iteratively reweighted Levenberg-Marquardt with a Cauchy loss whose scale shrinks to
    ``scale_px`` (wrong links stop pulling). ``relative`` rotations (the gyro's, frames up to
    ``gap`` apart) enter as a quadratic prior, ``rotation_px_per_rad`` pixels per radian of
    disagreement: over a plane seen obliquely a rotation and a shift of the camera trade
    against each other in the map links (a pose 10 cm / 6.7 deg off fitted its links with a
    median 2.8 px against the truth's 4.3 px), and the gyro tells them apart. Returns the fit of every pose whose block has map
    links (nothing else fixes the gauge). Long missions are solved in blocks of ``window``
    frames overlapping by ``margin`` on each side, so the work grows linearly with the mission.
    """
    order = sorted(poses)
    if len(order) <= window:
        return _adjust_block(normal_xyz, origin_xyz, order, poses, cameras, links, pairs, relative,
                             rotation_px_per_rad, gap=gap, scale_px=scale_px, inlier_px=inlier_px,
                             iterations=iterations)
    out: dict[int, FrameFit] = {}
    step = max(1, window - 2 * margin)
    for start in range(0, len(order), step):
        block = order[max(0, start - margin) : start + step + margin]
        inside = set(block)
        fits = _adjust_block(
            normal_xyz, origin_xyz, block, poses, cameras, links,
            [p for p in pairs if p.a in inside and p.b in inside],
            [r for r in relative if r.a in inside and r.b in inside], rotation_px_per_rad, gap=gap,
            scale_px=scale_px, inlier_px=inlier_px, iterations=iterations,
        )
        out.update({i: fits[i] for i in order[start : start + step] if i in fits})
    return out


def _adjust_block(
    normal_xyz: FloatArray,
    origin_xyz: FloatArray,
    order: Sequence[int],
    poses: Mapping[int, Pose],
    cameras: Mapping[int, Camera],
    links: Mapping[int, MapLinks],
    pairs: Sequence[PairMatches],
    relative: Sequence[RelativeRotation],
    rotation_px_per_rad: float,
    *,
    gap: int,
    scale_px: float,
    inlier_px: float,
    iterations: int,
) -> dict[int, FrameFit]:
    col = {i: k for k, i in enumerate(order)}
    if not any(len(links[i].points_xy) for i in order if i in links):
        return {}
    used = [p for p in pairs if p.a in col and p.b in col]
    colours = np.arange(len(order)) % (gap + 1)  # frames of one colour share no residual row
    problem = _Problem(normal_xyz, origin_xyz, order, poses, cameras, links, used, [], 0.0)
    x = _solve(problem, colours, scale_px, iterations)
    gyro = [r for r in relative if r.a in col and r.b in col]
    if gyro:
        # a gyro that disagrees with the images (not aligned with the camera, or wrong) would
        # bend every pose: it is kept only when the links' cost grows little with it
        with_gyro = _Problem(normal_xyz, origin_xyz, order, poses, cameras, links, used, gyro, rotation_px_per_rad)
        x_gyro = _solve(with_gyro, colours, scale_px, iterations)
        alone, joint = _data_cost(problem, x, scale_px), _data_cost(with_gyro, x_gyro, scale_px)
        if joint <= _MAX_GYRO_COST_RATIO * alone:
            problem, x = with_gyro, x_gyro
    ok_map, ok_pair = problem.agreeing(x, inlier_px)
    half = len(ok_pair)
    count = len(order)
    map_count = np.bincount(problem.m_frame[ok_map], minlength=count)
    mission_count = np.bincount(problem.src[:half][ok_pair], minlength=count) + np.bincount(
        problem.dst[:half][ok_pair], minlength=count
    )
    links_count = np.bincount(problem.m_frame, minlength=count) + np.bincount(problem.src, minlength=count)
    R, t = problem.current(x)
    return {
        i: FrameFit(Pose(R[k], t[k]), int(map_count[k]), int(mission_count[k]), int(links_count[k]))
        for k, i in enumerate(order)
    }


#: residual rows whose normal-equation blocks are summed at once (see ``_Problem.normal_equations``)
_ROWS_PER_SUM = 8192

#: the gyro prior is not used when it raises the links' robust cost by more than this factor
_MAX_GYRO_COST_RATIO = 1.2


def _data_cost(problem: _Problem, x: FloatArray, scale_px: float) -> float:
    """The robust cost of the links (map and mission) alone, at ``scale_px``."""
    res = problem.residuals(x)[problem.robust_rows]
    return _cost(res, np.ones(len(res), dtype=bool), scale_px)


def _solve(problem: _Problem, colours: NDArray[np.int64], scale_px: float, iterations: int) -> FloatArray:
    """Per-frame updates x (F, 6) minimising the problem's cost from x = 0."""
    robust = problem.robust_rows
    x = np.zeros((len(problem.rot0), 6))
    damping = 1e-3
    for it in range(iterations):
        scale = scale_px * max(1.0, 4.0 * 0.7**it)  # graduated: start wide, end at scale_px
        res = problem.residuals(x)
        weights = np.where(robust, 1.0 / (1.0 + (np.linalg.norm(res, axis=1) / scale) ** 2), 1.0)
        cost = _cost(res, robust, scale)
        jac = problem.jacobians(x, colours)
        H, g = problem.normal_equations(res, jac, weights)
        while True:
            step = np.linalg.solve(H + damping * np.diag(np.diag(H) + 1e-9), -g).reshape(-1, 6)
            new_res = problem.residuals(x + step)
            new_cost = _cost(new_res, robust, scale)
            if new_cost <= cost or damping > 1e6:
                break
            damping *= 10.0
        if new_cost > cost:
            break
        x, damping = x + step, max(damping / 10.0, 1e-7)
        if np.abs(step).max() < 1e-7:
            break
    return x


def _cost(res: FloatArray, robust: NDArray[np.bool_], scale: float) -> float:
    """Cauchy cost of the robust rows, quadratic of the others (both ~ (e / scale)^2 near 0)."""
    sq = (np.linalg.norm(res, axis=1) / scale) ** 2
    return float(np.sum(np.log1p(sq[robust])) + np.sum(sq[~robust]))


def pair_inliers(
    normal_xyz: FloatArray,
    origin_xyz: FloatArray,
    poses: Mapping[int, Pose],
    cameras: Mapping[int, Camera],
    pairs: Sequence[PairMatches],
    *,
    inlier_px: float,
) -> list[int]:
    """Per pair, how many of its matches both plane transfers (a -> b, b -> a) put within
    ``inlier_px`` under ``poses`` (cam_from_world); pairs with a frame not in ``poses``: 0."""
    posed = [k for k, p in enumerate(pairs) if p.a in poses and p.b in poses]
    out = [0] * len(pairs)
    if not posed:
        return out
    order = sorted({i for k in posed for i in (pairs[k].a, pairs[k].b)})
    problem = _Problem(normal_xyz, origin_xyz, order, poses, cameras, {}, [pairs[k] for k in posed], [], 0.0)
    _, ok = problem.agreeing(np.zeros((len(order), 6)), inlier_px)
    owner = np.repeat(np.arange(len(posed)), [len(pairs[k].xy_a) for k in posed])  # pair of each match
    for k, count in zip(posed, np.bincount(owner[ok], minlength=len(posed)), strict=True):
        out[k] = int(count)
    return out


class _Problem:
    """Residuals (N, 2) of the adjustment as a function of per-frame updates x (F, 6):
    rotation vector (applied on the left of cam_from_world's rotation) and translation."""

    def __init__(
        self,
        normal_xyz: FloatArray,
        origin_xyz: FloatArray,
        order: Sequence[int],
        poses: Mapping[int, Pose],
        cameras: Mapping[int, Camera],
        links: Mapping[int, MapLinks],
        pairs: Sequence[PairMatches],
        relative: Sequence[RelativeRotation],
        rotation_px_per_rad: float,
    ) -> None:
        col = {i: k for k, i in enumerate(order)}
        self.rot0 = np.stack([poses[i].rotation for i in order])
        self.t0 = np.stack([poses[i].translation for i in order])
        self.intr = np.array([[cameras[i].fx, cameras[i].fy, cameras[i].cx, cameras[i].cy] for i in order])
        self.n = np.asarray(normal_xyz, dtype=np.float64)
        self.d0 = float(self.n @ np.asarray(origin_xyz, dtype=np.float64))
        with_links = [i for i in order if i in links]
        self.m_frame = np.concatenate([np.full(len(links[i].points_xy), col[i], np.int64) for i in with_links] + [np.zeros(0, np.int64)])
        self.m_xy = np.concatenate([links[i].points_xy for i in with_links] + [np.zeros((0, 2))])
        self.m_xyz = np.concatenate([links[i].points_xyz for i in with_links] + [np.zeros((0, 3))])
        # both directions of every match: a pixel in ``src`` transferred into ``dst``
        a = [np.full(len(p.xy_a), col[p.a], np.int64) for p in pairs]
        b = [np.full(len(p.xy_b), col[p.b], np.int64) for p in pairs]
        empty = [np.zeros(0, np.int64)]
        self.src = np.concatenate(a + b + empty)
        self.dst = np.concatenate(b + a + empty)
        src_xy = np.concatenate([p.xy_a for p in pairs] + [p.xy_b for p in pairs] + [np.zeros((0, 2))])
        self.dst_xy = np.concatenate([p.xy_b for p in pairs] + [p.xy_a for p in pairs] + [np.zeros((0, 2))])
        self.rays = np.c_[(src_xy - self.intr[self.src, 2:]) / self.intr[self.src, :2], np.ones(len(self.src))]
        # gyro priors: each 3-vector residual is laid out as two rows (x, y) and (z, 0)
        self.r_a = np.array([col[r.a] for r in relative], dtype=np.int64)
        self.r_b = np.array([col[r.b] for r in relative], dtype=np.int64)
        self.r_expected = np.stack([r.b_from_a for r in relative]) if relative else np.zeros((0, 3, 3))
        self.r_weight = rotation_px_per_rad
        nm, npair, nr = len(self.m_frame), len(self.src), len(self.r_a)
        self.first = np.concatenate([self.m_frame, self.src, self.r_a, self.r_a])
        self.second = np.concatenate([np.full(nm, -1), self.dst, self.r_b, self.r_b])
        self.robust_rows = np.r_[np.ones(nm + npair, bool), np.zeros(2 * nr, bool)]

    def current(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        return _rotations(x[:, :3]) @ self.rot0, self.t0 + x[:, 3:]

    def _project(self, R: FloatArray, t: FloatArray, frame: NDArray[np.int64], pts: FloatArray) -> FloatArray:
        cam = np.einsum("nij,nj->ni", R[frame], pts) + t[frame]
        z = np.where(np.abs(cam[:, 2]) < 1e-9, 1e-9, cam[:, 2])
        return np.asarray(cam[:, :2] / z[:, None] * self.intr[frame, :2] + self.intr[frame, 2:])

    def residuals(self, x: FloatArray) -> FloatArray:
        R, t = self.current(x)
        out = [self._project(R, t, self.m_frame, self.m_xyz) - self.m_xy]
        if len(self.src):
            centres = -np.einsum("nji,nj->ni", R[self.src], t[self.src])  # -R^T t
            dirs = np.einsum("nji,nj->ni", R[self.src], self.rays)
            denom = dirs @ self.n
            denom = np.where(np.abs(denom) < 1e-9, 1e-9, denom)
            ground = centres + ((self.d0 - centres @ self.n) / denom)[:, None] * dirs
            out.append(self._project(R, t, self.dst, ground) - self.dst_xy)
        if len(self.r_a):
            # E = R_b R_a^T expected^T ~ I + [v]x: v ~ the disagreement's rotation vector
            E = R[self.r_b] @ R[self.r_a].transpose(0, 2, 1) @ self.r_expected.transpose(0, 2, 1)
            v = 0.5 * np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], axis=1)
            v = v * self.r_weight
            out.append(v[:, :2])
            out.append(np.c_[v[:, 2], np.zeros(len(v))])
        return np.concatenate(out)

    def agreeing(self, x: FloatArray, inlier_px: float) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Which map links (K,) and which mission matches (M,) agree with the poses at ``x``
        within ``inlier_px``; a match agrees when both of its transfers do."""
        err = np.linalg.norm(self.residuals(x), axis=1)
        nm, half = len(self.m_frame), len(self.src) // 2
        return err[:nm] < inlier_px, np.maximum(err[nm : nm + half], err[nm + half : nm + 2 * half]) < inlier_px

    def jacobians(self, x: FloatArray, colours: NDArray[np.int64], eps: float = 1e-6) -> tuple[FloatArray, FloatArray]:
        """Forward differences, one colour of frames at a time: (N, 2, 6) w.r.t. the first
        frame of each residual row (its own frame, ``src``, ``a``) and w.r.t. the second
        (``dst``, ``b``; zero for map links)."""
        base = self.residuals(x)
        first, second = self.first, self.second
        j_first = np.zeros((len(base), 2, 6))
        j_second = np.zeros((len(base), 2, 6))
        for c in np.unique(colours):
            for p in range(6):
                moved = x.copy()
                moved[colours == c, p] += eps
                d = (self.residuals(moved) - base) / eps
                in_first = colours[first] == c
                in_second = (second >= 0) & (colours[np.maximum(second, 0)] == c)
                j_first[in_first, :, p] = d[in_first]
                j_second[in_second, :, p] = d[in_second]
        return j_first, j_second

    def normal_equations(
        self, res: FloatArray, jac: tuple[FloatArray, FloatArray], weights: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """H (6F, 6F) and g (6F,) of the weighted least squares, summed over
        :data:`_ROWS_PER_SUM` residual rows at a time: each row's 6 x 6 blocks are held only for
        its chunk, so memory stays that of H however many matches a block of frames has."""
        first, second = self.first, self.second
        count = len(self.rot0)
        ja, jb = jac
        H = np.zeros(count * count * 36)
        g = np.zeros(count * 6)
        for lo in range(0, len(first), _ROWS_PER_SUM):
            chunk = slice(lo, lo + _ROWS_PER_SUM)
            f1, f2, ja_c, jb_c, r_c = first[chunk], second[chunk], ja[chunk], jb[chunk], res[chunk]
            w = weights[chunk][:, None, None]
            two = f2 >= 0  # rows with a second frame (mission matches, gyro priors)
            fa, fb = f1[two], f2[two]
            ja2, jb2, w2, r2 = ja_c[two], jb_c[two], w[two], r_c[two]
            cross = np.einsum("nki,nkj->nij", w2 * ja2, jb2)
            # blocks (N, 6, 6) summed into H (F, F, 6, 6) at (row frame, column frame): one bincount
            rows = np.concatenate([f1, fb, fa, fb])
            cols = np.concatenate([f1, fb, fb, fa])
            blocks = np.concatenate([
                np.einsum("nki,nkj->nij", w * ja_c, ja_c), np.einsum("nki,nkj->nij", w2 * jb2, jb2),
                cross, cross.transpose(0, 2, 1),
            ])
            index = (rows * count + cols)[:, None] * 36 + np.arange(36)
            H += np.bincount(index.ravel(), weights=blocks.reshape(-1), minlength=count * count * 36)
            grads = np.concatenate([np.einsum("nki,nk->ni", w * ja_c, r_c), np.einsum("nki,nk->ni", w2 * jb2, r2)])
            at = np.concatenate([f1, fb])[:, None] * 6 + np.arange(6)
            g += np.bincount(at.ravel(), weights=grads.reshape(-1), minlength=count * 6)
        blocked = H.reshape(count, count, 6, 6)
        return blocked.transpose(0, 2, 1, 3).reshape(6 * count, 6 * count), g
