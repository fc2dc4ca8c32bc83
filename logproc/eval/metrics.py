"""The paper's localization metrics, evo's APE / RPE, and the per-status breakdown.

Everything works on :class:`~logproc.eval.trajectory.Trajectory` arrays. Errors of a frame:
translation = distance between the camera centres (m), rotation = angle of
``R_gt^T R_est`` (degrees; a quaternion and its negation are the same rotation, so they score
the same). Recall = share of **all** ground-truth frames whose estimate is within both bounds
of a threshold; a frame without an estimate counts as a failure.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from logproc.errors import EvalError
from logproc.eval.align import Alignment, AlignMode, align
from logproc.eval.associate import DEFAULT_T_MAX_DIFF_NS, Association, associate
from logproc.eval.trajectory import Trajectory
from logproc.geometry import FloatArray
from logproc.records import LocalizationResult, LocalizationStatus

#: Status of a ground-truth frame that has no localization result at all.
MISSING = "missing"
#: Row order of the breakdown: the enum's order (anchor, temporal, refined, failed), then missing.
STATUS_ORDER = (*(s.value for s in LocalizationStatus), MISSING)


@dataclass(frozen=True)
class Threshold:
    """A frame is within it when translation error <= ``translation_m`` and rotation <= ``rotation_deg``."""

    translation_m: float
    rotation_deg: float

    def __post_init__(self) -> None:
        if not (self.translation_m > 0 and self.rotation_deg > 0):
            raise EvalError(
                f"thresholds must be positive, got ({self.translation_m} m, {self.rotation_deg} deg)",
                hint="give them as --thresholds METRES,DEGREES ...",
            )

    @property
    def label(self) -> str:
        return f"{self.translation_m:.3g} m, {self.rotation_deg:.3g}°"


#: The paper's (Aqualoc) thresholds; bench cases bring their own (scaled by the scene size).
DEFAULT_THRESHOLDS = (Threshold(0.1, 5.0), Threshold(0.5, 15.0))


@dataclass(frozen=True)
class EvalConfig:
    """How estimates are scored. Times in integer nanoseconds."""

    thresholds: tuple[Threshold, ...] = DEFAULT_THRESHOLDS
    t_max_diff_ns: int = DEFAULT_T_MAX_DIFF_NS
    t_offset_ns: int = 0
    align: AlignMode = "none"
    #: RPE step, in associated frames (evo's default: delta = 1 frame, consecutive pairs).
    rpe_delta: int = 1

    def __post_init__(self) -> None:
        if not self.thresholds:
            raise EvalError("at least one threshold is needed")
        if self.rpe_delta < 1:
            raise EvalError(f"the RPE delta must be >= 1 frame, got {self.rpe_delta}")

    def to_dict(self) -> dict[str, object]:
        return {
            "thresholds": [[t.translation_m, t.rotation_deg] for t in self.thresholds],
            "t_max_diff_ns": self.t_max_diff_ns,
            "t_offset_ns": self.t_offset_ns,
            "align": self.align,
            "rpe_delta_frames": self.rpe_delta,
        }


@dataclass(frozen=True)
class ErrorStats:
    """evo's statistics of an error array; NaN when it is empty."""

    n: int
    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float

    @staticmethod
    def of(errors: FloatArray) -> ErrorStats:
        e = np.asarray(errors, dtype=np.float64)
        e = e[np.isfinite(e)]
        if len(e) == 0:
            nan = math.nan
            return ErrorStats(0, nan, nan, nan, nan, nan, nan, nan)
        sse = float(np.sum(e**2))
        return ErrorStats(
            n=len(e),
            rmse=math.sqrt(sse / len(e)),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            sse=sse,
        )

    def to_dict(self) -> dict[str, float | int | None]:
        return {k: _finite_or_none(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class PoseErrorMetric:
    """APE or RPE as evo defines them, for three pose relations.

    ``translation_part`` (m), ``rotation_angle_deg`` (°) and evo's unit-less ``rotation_part``
    (``||R_E - I||_F``) of the error poses ``E``.
    """

    name: str
    n_pairs: int
    translation_part: ErrorStats
    rotation_angle_deg: ErrorStats
    rotation_part: ErrorStats

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "n_pairs": self.n_pairs,
            "translation_part_m": self.translation_part.to_dict(),
            "rotation_angle_deg": self.rotation_angle_deg.to_dict(),
            "rotation_part": self.rotation_part.to_dict(),
        }


@dataclass(frozen=True)
class StatusGroup:
    """The ground-truth frames whose localization result has one status.

    ``share`` = n / all GT frames; ``recall[k]`` = within threshold k among these frames;
    ``within_of_all[k]`` = within threshold k, as a share of all GT frames (sums to the recall).
    """

    status: str
    n: int
    share: float
    n_with_pose: int
    recall: tuple[float, ...]
    within_of_all: tuple[float, ...]
    translation_median_m: float
    rotation_median_deg: float

    def to_dict(self) -> dict[str, object]:
        return {
            "status": self.status,
            "n": self.n,
            "share": self.share,
            "n_with_pose": self.n_with_pose,
            "recall": [_finite_or_none(r) for r in self.recall],
            "within_of_all": list(self.within_of_all),
            "translation_median_m": _finite_or_none(self.translation_median_m),
            "rotation_median_deg": _finite_or_none(self.rotation_median_deg),
        }


@dataclass(frozen=True)
class EvalResult:
    """Scores of one estimate against one ground truth.

    Per ground-truth frame (N_gt,): ``translation_errors_m`` and ``rotation_errors_deg`` (NaN
    where there is no estimate), ``frame_status`` (a status name, ``"missing"`` without a
    result, all ``""`` when no results were given). ``est`` is the estimate after alignment.
    """

    config: EvalConfig
    gt: Trajectory
    est: Trajectory
    association: Association
    alignment: Alignment
    translation_errors_m: FloatArray
    rotation_errors_deg: FloatArray
    frame_status: tuple[str, ...]
    recall: tuple[float, ...]
    translation: ErrorStats
    rotation: ErrorStats
    ape: PoseErrorMetric
    rpe: PoseErrorMetric
    by_status: tuple[StatusGroup, ...] | None
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def n_gt(self) -> int:
        return len(self.gt)

    @property
    def n_est(self) -> int:
        return len(self.est)

    @property
    def n_matched(self) -> int:
        return self.association.num_matched

    def within(self, k: int) -> NDArray[np.bool_]:
        """(N_gt,) frames within threshold ``k`` (missing frames are not)."""
        th = self.config.thresholds[k]
        with np.errstate(invalid="ignore"):
            return (self.translation_errors_m <= th.translation_m) & (
                self.rotation_errors_deg <= th.rotation_deg
            )


def rotation_errors_deg(rot_a: FloatArray, rot_b: FloatArray) -> FloatArray:
    """Angles (degrees) of ``rot_a[i]^T rot_b[i]`` for rotations (N, 3, 3) -> (N,).

    Uses the chordal distance below 90° (exact near zero, where ``arccos`` of the trace is not)
    and the trace above.
    """
    a = np.asarray(rot_a, dtype=np.float64).reshape(-1, 3, 3)
    b = np.asarray(rot_b, dtype=np.float64).reshape(-1, 3, 3)
    trace = np.einsum("nij,nij->n", a, b)  # trace(a^T b)
    from_trace = np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))
    chord = np.linalg.norm((a - b).reshape(-1, 9), axis=1) / (2.0 * math.sqrt(2.0))
    from_chord = 2.0 * np.arcsin(np.clip(chord, 0.0, 1.0))
    angle = np.where(from_trace < math.pi / 2, from_chord, from_trace)
    return np.asarray(np.degrees(angle), dtype=np.float64)


def _relative(
    rot_a: FloatArray, t_a: FloatArray, rot_b: FloatArray, t_b: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``inv(A) @ B`` for batches: rotations (N, 3, 3), translations (N, 3)."""
    rot = np.einsum("nji,njk->nik", rot_a, rot_b)
    trans = np.einsum("nji,nj->ni", rot_a, t_b - t_a)
    return rot, trans


def _pose_error_metric(name: str, rot_e: FloatArray, t_e: FloatArray) -> PoseErrorMetric:
    identity = np.eye(3)
    frob = np.linalg.norm((rot_e - identity).reshape(-1, 9), axis=1)
    angle = rotation_errors_deg(np.broadcast_to(identity, rot_e.shape), rot_e)
    return PoseErrorMetric(
        name=name,
        n_pairs=len(rot_e),
        translation_part=ErrorStats.of(np.linalg.norm(t_e, axis=1)),
        rotation_angle_deg=ErrorStats.of(angle),
        rotation_part=ErrorStats.of(frob),
    )


def ape(gt: Trajectory, est: Trajectory) -> PoseErrorMetric:
    """evo's APE of paired poses (same length): ``E_i = inv(P_est,i) @ Q_gt,i``.

    The translation part is the distance between the positions (evo computes it that way).
    """
    rot_e, _ = _relative(est.rotations, est.positions_xyz, gt.rotations, gt.positions_xyz)
    metric = _pose_error_metric("APE", rot_e, est.positions_xyz - gt.positions_xyz)
    return metric


def rpe(gt: Trajectory, est: Trajectory, delta: int = 1) -> PoseErrorMetric:
    """evo's RPE of paired poses (same length), consecutive pairs ``(i, i + delta)``.

    ``E_i = inv(inv(Q_i) Q_j) @ inv(P_i) P_j`` with Q the ground truth and P the estimate.
    """
    n = len(gt) - delta
    if n <= 0:
        empty = np.zeros((0, 3, 3))
        return _pose_error_metric("RPE", empty, np.zeros((0, 3)))
    i, j = np.arange(n), np.arange(delta, delta + n)
    q_rot, q_t = _relative(gt.rotations[i], gt.positions_xyz[i], gt.rotations[j], gt.positions_xyz[j])
    p_rot, p_t = _relative(
        est.rotations[i], est.positions_xyz[i], est.rotations[j], est.positions_xyz[j]
    )
    rot_e, t_e = _relative(q_rot, q_t, p_rot, p_t)
    return _pose_error_metric("RPE", rot_e, t_e)


def frame_statuses(
    gt: Trajectory, results: Sequence[LocalizationResult], config: EvalConfig
) -> tuple[str, ...]:
    """Status name of each GT frame's result (associated by stamp), ``"missing"`` if none."""
    ordered = sorted(results, key=lambda r: r.stamp_ns)
    stamps = np.array([r.stamp_ns for r in ordered], dtype=np.int64)
    assoc = associate(
        gt.stamps_ns, stamps, t_max_diff_ns=config.t_max_diff_ns, t_offset_ns=config.t_offset_ns
    )
    return tuple(
        ordered[int(j)].status.value if j >= 0 else MISSING for j in assoc.est_index
    )


def evaluate(
    gt: Trajectory,
    est: Trajectory,
    config: EvalConfig | None = None,
    *,
    results: Sequence[LocalizationResult] | None = None,
    meta: dict[str, object] | None = None,
) -> EvalResult:
    """Score ``est`` against ``gt`` (both ``world_from_cam``).

    ``results`` (the ``/logproc/localization`` messages), when given, adds the per-status
    breakdown. Alignment, when asked for, is estimated on the associated positions and applied
    to the whole estimate before any metric.
    """
    config = config or EvalConfig()
    if len(gt) == 0:
        raise EvalError("the ground truth has no poses", hint="check the GT file or --gt-topic")
    assoc = associate(
        gt.stamps_ns, est.stamps_ns, t_max_diff_ns=config.t_max_diff_ns, t_offset_ns=config.t_offset_ns
    )
    gt_idx = np.flatnonzero(assoc.matched)
    est_idx = assoc.est_index[gt_idx]
    alignment = align(est.positions_xyz[est_idx], gt.positions_xyz[gt_idx], config.align)
    if config.align != "none":
        est = est.transformed(alignment.rotation, alignment.translation, alignment.scale)
    gt_m, est_m = gt.subset(gt_idx), est.subset(est_idx)

    t_err = np.full(len(gt), np.nan)
    r_err = np.full(len(gt), np.nan)
    t_err[gt_idx] = np.linalg.norm(est_m.positions_xyz - gt_m.positions_xyz, axis=1)
    r_err[gt_idx] = rotation_errors_deg(gt_m.rotations, est_m.rotations)

    statuses = frame_statuses(gt, results, config) if results is not None else ("",) * len(gt)
    partial = EvalResult(
        config=config,
        gt=gt,
        est=est,
        association=assoc,
        alignment=alignment,
        translation_errors_m=t_err,
        rotation_errors_deg=r_err,
        frame_status=statuses,
        recall=(),
        translation=ErrorStats.of(t_err),
        rotation=ErrorStats.of(r_err),
        ape=ape(gt_m, est_m),
        rpe=rpe(gt_m, est_m, config.rpe_delta),
        by_status=None,
        meta=dict(meta or {}),
    )
    within = [partial.within(k) for k in range(len(config.thresholds))]
    recall = tuple(float(np.count_nonzero(w)) / len(gt) for w in within)
    by_status = _by_status(partial, within) if results is not None else None
    return dataclasses.replace(partial, recall=recall, by_status=by_status)


def looks_inverted(gt: Trajectory, est: Trajectory, res: EvalResult) -> bool:
    """True when the estimate scores far better read the other way round: the poses are
    probably ``cam_from_world`` (COLMAP's direction) where ``world_from_cam`` is expected."""
    if res.n_matched == 0:
        return False
    try:
        flipped = evaluate(gt, est.inverted(), res.config)
    except EvalError:
        return False
    now, then = res.recall[-1], flipped.recall[-1]
    return then >= 0.5 and then > 2.0 * now


def _by_status(res: EvalResult, within: list[NDArray[np.bool_]]) -> tuple[StatusGroup, ...]:
    status = np.array(res.frame_status)
    groups = []
    for name in STATUS_ORDER:
        mask = status == name
        n = int(np.count_nonzero(mask))
        if n == 0 and name == MISSING:
            continue
        has_pose = mask & res.association.matched
        groups.append(
            StatusGroup(
                status=name,
                n=n,
                share=n / res.n_gt,
                n_with_pose=int(np.count_nonzero(has_pose)),
                recall=tuple(
                    float(np.count_nonzero(w & mask)) / n if n else math.nan for w in within
                ),
                within_of_all=tuple(float(np.count_nonzero(w & mask)) / res.n_gt for w in within),
                translation_median_m=_median(res.translation_errors_m[has_pose]),
                rotation_median_deg=_median(res.rotation_errors_deg[has_pose]),
            )
        )
    return tuple(groups)


def _median(values: FloatArray) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _finite_or_none(value: float | int) -> float | int | None:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
