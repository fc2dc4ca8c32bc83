"""Umeyama alignment of an estimated trajectory to the ground truth (evo's ``--align``).

Off by default in logproc: the map frame *is* the ground truth's frame, so an alignment would
hide a mis-registered map. Use it to judge the shape of a trajectory made in another frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from logproc.errors import EvalError
from logproc.geometry import FloatArray

AlignMode = Literal["none", "se3", "sim3"]
ALIGN_MODES: tuple[AlignMode, ...] = ("none", "se3", "sim3")


@dataclass(frozen=True)
class Alignment:
    """``gt ≈ scale * rotation @ est + translation``; rotation (3, 3), translation (3,)."""

    mode: AlignMode
    rotation: FloatArray
    translation: FloatArray
    scale: float = 1.0

    @staticmethod
    def identity() -> Alignment:
        return Alignment("none", np.eye(3), np.zeros(3), 1.0)

    def to_dict(self) -> dict[str, object]:
        return {
            "mode": self.mode,
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
            "scale": self.scale,
        }


def umeyama(source_xyz: FloatArray, target_xyz: FloatArray, *, with_scale: bool) -> Alignment:
    """Least-squares similarity mapping ``source`` (N, 3) onto ``target`` (N, 3) (Umeyama 1991)."""
    src = np.asarray(source_xyz, dtype=np.float64)
    dst = np.asarray(target_xyz, dtype=np.float64)
    n = len(src)
    if n < 3:
        raise EvalError(
            f"alignment needs at least 3 associated poses, got {n}",
            hint="use --align none, or check the association (--t-max-diff, --t-offset)",
        )
    mu_src, mu_dst = src.mean(axis=0), dst.mean(axis=0)
    src_c, dst_c = src - mu_src, dst - mu_dst
    cov = dst_c.T @ src_c / n
    u, d, vt = np.linalg.svd(cov)
    if d[0] <= 1e-15 or d[1] <= 1e-9 * d[0]:
        raise EvalError(
            "alignment is degenerate: the associated positions are (nearly) collinear",
            hint="use --align none",
        )
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1.0
    rotation = u @ s @ vt
    scale = float(np.trace(np.diag(d) @ s) / np.mean(np.sum(src_c**2, axis=1))) if with_scale else 1.0
    translation = mu_dst - scale * rotation @ mu_src
    return Alignment("sim3" if with_scale else "se3", rotation, translation, scale)


def align(source_xyz: FloatArray, target_xyz: FloatArray, mode: AlignMode) -> Alignment:
    """The alignment of ``mode`` ("none" gives the identity)."""
    if mode == "none":
        return Alignment.identity()
    if mode not in ALIGN_MODES:
        raise EvalError(f"unknown alignment {mode!r}", hint=f"use one of {', '.join(ALIGN_MODES)}")
    return umeyama(source_xyz, target_xyz, with_scale=mode == "sim3")
