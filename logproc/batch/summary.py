"""The campaign summary: ``OUT_DIR/summary.md`` (a table) and ``OUT_DIR/summary.json``."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from logproc.batch.mission import OUTPUT_NAME, MissionOutcome, write_atomic
from logproc.provenance import versions
from logproc.records import LocalizationStatus

SUMMARY_FORMAT = "logproc.batch.summary/1"
STATUSES = [s.value for s in LocalizationStatus]


@dataclass(frozen=True)
class CampaignResult:
    name: str
    campaign_file: Path
    out_dir: Path
    executor: str
    map_dir: Path
    map_reused: bool
    outcomes: list[MissionOutcome]
    wall_s: float  # a duration: no wall-clock time reaches an output

    def count(self, status: str) -> int:
        return sum(o.status == status for o in self.outcomes)

    @property
    def failed(self) -> list[MissionOutcome]:
        return [o for o in self.outcomes if o.status == "failed"]

    @property
    def nodes(self) -> list[str]:
        """Every node a mission's tasks ran on."""
        return sorted({n for o in self.outcomes for n in o.nodes})


def summary_doc(result: CampaignResult) -> dict[str, Any]:
    missions = []
    for o in result.outcomes:
        doc = o.to_dict()
        doc["output"] = f"{o.name}/{OUTPUT_NAME}" if o.status != "failed" else None
        missions.append(doc)
    return {
        "format": SUMMARY_FORMAT,
        "campaign": result.name,
        "campaign_file": str(result.campaign_file),
        "executor": result.executor,
        "map": {"directory": str(result.map_dir), "reused": result.map_reused},
        "totals": {
            "missions": len(result.outcomes),
            **{s: result.count(s) for s in ("done", "skipped", "failed")},
            "frames": sum(o.frames for o in result.outcomes),
            "localized": sum(o.localized for o in result.outcomes),
            "seconds": sum(o.seconds for o in result.outcomes),
            "cpu_seconds": sum(o.cpu_seconds for o in result.outcomes),
            "nodes": result.nodes,
        },
        "wall_s": result.wall_s,
        "versions": versions(),
        "missions": missions,
    }


def _thresholds(recall: Sequence[dict[str, float]]) -> str:
    return " / ".join(f"{_num(r['translation_m'])} m {_num(r['rotation_deg'])}°" for r in recall)


def _num(x: float) -> str:
    return f"{x:g}"


def _cell(text: str, limit: int = 200) -> str:
    text = " ".join(text.split()).replace("|", "\\|")
    return text if len(text) <= limit else text[: limit - 1] + "…"


def summary_markdown(result: CampaignResult) -> str:
    thresholds = {_thresholds(o.recall) for o in result.outcomes if o.recall}
    shared = next(iter(thresholds)) if len(thresholds) == 1 else None
    recall_head = f"recall % ({shared})" if shared else "recall %"
    head = ["mission", "status", "frames", "localized", *STATUSES, recall_head, "chunks", "s", "cpu s", "error"]
    lines = [
        f"# Campaign {result.name}",
        "",
        f"{len(result.outcomes)} missions: {result.count('done')} done, {result.count('skipped')} skipped "
        f"(done before), {result.count('failed')} failed; executor {result.executor}; "
        f"{result.wall_s:.1f} s; map {result.map_dir}{' (reused)' if result.map_reused else ''}.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join("---" if i < 2 or i == len(head) - 1 else "---:" for i in range(len(head))) + "|",
    ]
    for o in result.outcomes:
        if o.recall:
            values = " / ".join(f"{100 * r['recall']:.1f}" for r in o.recall)
            recall = values if shared else f"{values} ({_thresholds(o.recall)})"
        else:
            recall = "–"
        counts = [str(o.counts.get(s, 0)) if o.frames else "–" for s in STATUSES]
        row = [
            o.name, o.status, str(o.frames) if o.frames else "–", str(o.localized) if o.frames else "–",
            *counts, recall, str(o.chunks) if o.chunks else "–", f"{o.seconds:.1f}", f"{o.cpu_seconds:.1f}",
            _cell(o.error or ""),
        ]
        lines.append("| " + " | ".join(row) + " |")
    total_frames = sum(o.frames for o in result.outcomes)
    total_loc = sum(o.localized for o in result.outcomes)
    nodes = result.nodes
    lines += [
        "",
        f"Total: {total_loc}/{total_frames} frames localized; {sum(o.seconds for o in result.outcomes):.1f} "
        f"worker seconds on {len(nodes)} node{'s' if len(nodes) != 1 else ''} ({', '.join(nodes) or '–'}). Each mission's output is `<mission>/localized.mcap` (+ `eval.md`, `eval.json` with "
        "ground truth); `s` / `cpu s`: this run's worker wall / CPU seconds (0 for a skipped mission).",
        "",
    ]
    return "\n".join(lines)


def write_summary(result: CampaignResult) -> tuple[Path, Path]:
    md, js = result.out_dir / "summary.md", result.out_dir / "summary.json"
    write_atomic(js, json.dumps(summary_doc(result), indent=1, allow_nan=False) + "\n")
    write_atomic(md, summary_markdown(result))
    return md, js
