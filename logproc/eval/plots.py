"""PNG plots of an :class:`~logproc.eval.metrics.EvalResult` (matplotlib, Agg, no pyplot).

``trajectory_topdown.png``: ground truth as a line, estimates coloured by translation error,
frames without an estimate marked; ``errors_over_time.png``; ``cumulative_errors.png``
(share of *all* ground-truth frames below an error, so the curve tops out at the share localized).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Literal

import numpy as np

from logproc.errors import EvalError
from logproc.eval.metrics import MISSING, EvalResult
from logproc.eval.report import write_atomic
from logproc.geometry import NS_PER_S

Plane = Literal["auto", "xy", "xz", "yz"]
_AXES = {"x": 0, "y": 1, "z": 2}
_STATUS_COLOURS = {
    "anchor": "tab:blue",
    "temporal": "tab:green",
    "refined": "tab:purple",
    "failed": "tab:red",
    MISSING: "tab:red",
    "": "tab:blue",
}


def _figure(width: float, height: float) -> Any:
    # A bare Figure renders with the Agg canvas: no pyplot, no process-wide backend switch.
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    write_atomic(path, buf.getvalue())
    return path


def top_down_axes(positions_xyz: np.ndarray[Any, Any], plane: Plane = "auto") -> tuple[int, int]:
    """The two world axes to plot: ``plane``, or (auto) drop the axis the GT spans least."""
    if plane != "auto":
        if plane not in ("xy", "xz", "yz"):
            raise EvalError(f"unknown plot plane {plane!r}", hint="use auto, xy, xz or yz")
        return _AXES[plane[0]], _AXES[plane[1]]
    extent = np.ptp(positions_xyz, axis=0) if len(positions_xyz) else np.ones(3)
    keep = sorted(int(i) for i in np.argsort(extent)[1:])
    return keep[0], keep[1]


def plot_trajectory(res: EvalResult, path: Path, *, plane: Plane = "auto") -> Path:
    a, b = top_down_axes(res.gt.positions_xyz, plane)
    names = "xyz"
    fig = _figure(7.0, 6.0)
    ax = fig.add_subplot()
    gt = res.gt.positions_xyz
    ax.plot(gt[:, a], gt[:, b], "-", color="0.2", lw=1.2, label="ground truth", zorder=1)
    ax.plot(gt[:1, a], gt[:1, b], "o", color="0.2", ms=5, zorder=1)
    matched = res.association.matched
    est_idx = res.association.est_index[matched]
    used = np.zeros(res.n_est, dtype=bool)
    used[est_idx] = True
    est = res.est.positions_xyz
    if np.any(~used):
        ax.scatter(est[~used, a], est[~used, b], s=8, c="0.65", label="estimate (no GT frame)", zorder=2)
    vmax = max(th.translation_m for th in res.config.thresholds)
    if len(est_idx):
        sc = ax.scatter(
            est[est_idx, a], est[est_idx, b], c=res.translation_errors_m[matched],
            cmap="viridis", vmin=0.0, vmax=vmax, s=22, edgecolors="none", label="estimate", zorder=3,
        )
        cbar = fig.colorbar(sc, ax=ax, extend="max")
        cbar.set_label("translation error (m)")
    missing = ~matched
    if np.any(missing):
        ax.scatter(gt[missing, a], gt[missing, b], marker="x", s=40, c="tab:red",
                   label=f"no estimate ({int(np.count_nonzero(missing))})", zorder=4)
    ax.set_xlabel(f"{names[a]} (m)")
    ax.set_ylabel(f"{names[b]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(_title(res, "top-down trajectory"), fontsize=10)
    return _save(fig, path)


def plot_errors_over_time(res: EvalResult, path: Path) -> Path:
    t = (res.gt.stamps_ns - res.gt.stamps_ns[0]) / NS_PER_S
    fig = _figure(8.0, 5.5)
    axes = fig.subplots(2, 1, sharex=True)
    statuses = res.frame_status
    matched = res.association.matched
    for ax, errors, unit, bound in (
        (axes[0], res.translation_errors_m, "translation error (m)", "translation_m"),
        (axes[1], res.rotation_errors_deg, "rotation error (°)", "rotation_deg"),
    ):
        ax.plot(t[matched], errors[matched], "-", color="0.75", lw=0.8, zorder=1)
        for name in dict.fromkeys(statuses):
            sel = matched & (np.array(statuses) == name)
            if np.any(sel):
                ax.scatter(t[sel], errors[sel], s=12, c=_STATUS_COLOURS.get(name, "tab:blue"),
                           label=name or "estimate", zorder=2)
        for th in res.config.thresholds:
            ax.axhline(getattr(th, bound), ls="--", lw=0.8, color="tab:orange")
        if np.any(~matched):
            # Frames without an estimate, along the bottom edge of the axes.
            ax.scatter(t[~matched], np.zeros(np.count_nonzero(~matched)), marker="x", s=30,
                       c="tab:red", transform=ax.get_xaxis_transform(), clip_on=False,
                       label="no estimate", zorder=3)
        ax.set_ylabel(unit)
        ax.set_ylim(bottom=0)
        ax.grid(True, lw=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("time since the first GT frame (s)")
    axes[0].set_title(_title(res, "errors over time (dashed: thresholds)"), fontsize=10)
    return _save(fig, path)


def plot_cumulative(res: EvalResult, path: Path) -> Path:
    fig = _figure(9.0, 4.0)
    axes = fig.subplots(1, 2)
    n = res.n_gt
    for ax, errors, unit, bound in (
        (axes[0], res.translation_errors_m, "translation error (m)", "translation_m"),
        (axes[1], res.rotation_errors_deg, "rotation error (°)", "rotation_deg"),
    ):
        e = np.sort(errors[np.isfinite(errors)])
        share = np.arange(1, len(e) + 1) / n
        limit = max(getattr(th, bound) for th in res.config.thresholds) * 1.5
        xs = np.concatenate([[0.0], e, [max(limit, e[-1] if len(e) else 0.0)]])
        ys = np.concatenate([[0.0], share, [share[-1] if len(share) else 0.0]])
        ax.step(xs, 100.0 * ys, where="post", color="tab:blue")
        for th in res.config.thresholds:
            x = getattr(th, bound)
            ax.axvline(x, ls="--", lw=0.8, color="tab:orange")
            ax.annotate(f"{100.0 * np.count_nonzero(e <= x) / n:.1f} %", (x, 2), fontsize=8,
                        xytext=(3, 0), textcoords="offset points", color="tab:orange")
        localized = res.n_matched / n
        ax.axhline(100.0 * localized, ls=":", lw=0.8, color="0.4")
        ax.annotate(f"localized {100.0 * localized:.1f} %", (0, 100.0 * localized), fontsize=8,
                    xytext=(3, -10), textcoords="offset points", color="0.4")
        ax.set_xlim(0, limit)
        ax.set_ylim(0, 100)
        ax.set_xlabel(unit)
        ax.grid(True, lw=0.3)
    axes[0].set_ylabel("GT frames with error ≤ x (%)")
    fig.suptitle(_title(res, "cumulative error (share of all GT frames)"), fontsize=10)
    return _save(fig, path)


def _title(res: EvalResult, what: str) -> str:
    label = str(res.meta.get("label", "")) if res.meta else ""
    return f"{label}: {what}" if label else what


def write_plots(res: EvalResult, out_dir: Path, *, plane: Plane = "auto") -> list[Path]:
    """All three plots into ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    return [
        plot_trajectory(res, out_dir / "trajectory_topdown.png", plane=plane),
        plot_errors_over_time(res, out_dir / "errors_over_time.png"),
        plot_cumulative(res, out_dir / "cumulative_errors.png"),
    ]
