"""Reports of an :class:`~logproc.eval.metrics.EvalResult`: a JSON document and markdown tables.

Files are written to a temporary name beside the target and renamed, so a reader never sees a
half-written report. Nothing in them depends on the wall clock.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from logproc import files
from logproc.errors import EvalError
from logproc.eval.metrics import EvalResult, PoseErrorMetric
from logproc.provenance import versions

#: Bumped when the JSON layout changes incompatibly.
REPORT_FORMAT = 1



def result_to_dict(res: EvalResult, *, frames: bool = True) -> dict[str, Any]:
    """The JSON document of a result; ``frames`` adds the per-frame errors and statuses."""
    doc: dict[str, Any] = {
        "format": REPORT_FORMAT,
        "config": res.config.to_dict(),
        "sources": res.meta,
        "versions": versions(),
        "counts": {
            "gt_frames": res.n_gt,
            "estimates": res.n_est,
            "associated": res.n_matched,
            "missing": res.n_gt - res.n_matched,
        },
        "recall": [
            {"translation_m": th.translation_m, "rotation_deg": th.rotation_deg, "recall": r}
            for th, r in zip(res.config.thresholds, res.recall, strict=True)
        ],
        "translation_error_m": res.translation.to_dict(),
        "rotation_error_deg": res.rotation.to_dict(),
        "ape": res.ape.to_dict(),
        "rpe": res.rpe.to_dict(),
        "alignment": res.alignment.to_dict(),
        "by_status": None if res.by_status is None else [g.to_dict() for g in res.by_status],
    }
    if frames:
        doc["frames"] = {
            "stamp_ns": res.gt.stamps_ns.tolist(),
            "translation_error_m": _nullable(res.translation_errors_m),
            "rotation_error_deg": _nullable(res.rotation_errors_deg),
            "dt_ns": res.association.dt_ns.tolist(),
            "status": list(res.frame_status),
        }
    return doc


def _nullable(values: np.ndarray[Any, Any]) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in values.tolist()]


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{100.0 * x:.1f} %"


def _num(x: float, digits: int) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f}"


def _pm(mean: float, std: float, digits: int) -> str:
    if not math.isfinite(mean):
        return "–"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines


def to_markdown(res: EvalResult, title: str | None = None) -> str:
    """Markdown: the paper's table, APE / RPE, and the per-status breakdown when known."""
    ths = res.config.thresholds
    lines: list[str] = []
    if title:
        lines += [f"### {title}", ""]
    header = ["GT frames", "localized"]
    header += [f"within {th.label}" for th in ths]
    header += ["median t (m)", "median R (°)", "mean ± std t (m)", "mean ± std R (°)"]
    row = [str(res.n_gt), f"{res.n_matched} ({_pct(res.n_matched / res.n_gt)})"]
    row += [_pct(r) for r in res.recall]
    row += [
        _num(res.translation.median, 4),
        _num(res.rotation.median, 3),
        _pm(res.translation.mean, res.translation.std, 4),
        _pm(res.rotation.mean, res.rotation.std, 3),
    ]
    lines += _table(header, [row])
    align_note = "no alignment" if res.alignment.mode == "none" else f"{res.alignment.mode} Umeyama alignment"
    if res.alignment.mode == "sim3":
        align_note += f", scale {res.alignment.scale:.4f}"
    lines += ["", f"APE and RPE as evo defines them ({align_note}; RPE delta = "
              f"{res.config.rpe_delta} frame(s), consecutive associated pairs):", ""]
    lines += _table(
        ["metric", "relation", "rmse", "mean", "median", "std", "min", "max", "pairs"],
        _metric_rows(res.ape) + _metric_rows(res.rpe),
    )
    if res.by_status is not None:
        lines += ["", "By status (share of all GT frames; recall among the status' frames):", ""]
        header = ["status", "frames", "share", *(f"within {th.label}" for th in ths)]
        header += ["median t (m)", "median R (°)"]
        rows = [
            [g.status, str(g.n), _pct(g.share), *(_pct(r) for r in g.recall),
             _num(g.translation_median_m, 4), _num(g.rotation_median_deg, 3)]
            for g in res.by_status
        ]
        lines += _table(header, rows)
    return "\n".join(lines) + "\n"


def _metric_rows(metric: PoseErrorMetric) -> list[list[str]]:
    rows = []
    for relation, stats, digits in (
        ("translation part (m)", metric.translation_part, 4),
        ("rotation angle (°)", metric.rotation_angle_deg, 3),
        ("rotation part (‖R−I‖F)", metric.rotation_part, 4),
    ):
        rows.append(
            [metric.name, relation]
            + [_num(getattr(stats, k), digits) for k in ("rmse", "mean", "median", "std", "min", "max")]
            + [str(metric.n_pairs)]
        )
    return rows


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    try:
        files.write_atomic(path, data)
    except OSError as err:
        raise EvalError(f"cannot write the report: {err.strerror}", path=path) from err


def write_json(path: Path, doc: dict[str, Any]) -> None:
    write_atomic(path, (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())


def write_markdown(path: Path, text: str) -> None:
    write_atomic(path, text.encode())
