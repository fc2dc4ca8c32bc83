"""The benchmark manifest (``bench/manifest.json``): cases, their files and thresholds."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from logproc.errors import EvalError
from logproc.eval.metrics import Threshold

#: Environment variable that overrides the bench folder.
BENCH_DIR_ENV = "LOGPROC_BENCH_DIR"
MANIFEST_NAME = "manifest.json"


def default_bench_dir() -> Path:
    """``$LOGPROC_BENCH_DIR``, else ``../shared/bench`` beside the repository."""
    env = os.environ.get(BENCH_DIR_ENV)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3] / "shared" / "bench"


@dataclass(frozen=True)
class BenchCase:
    """One accuracy case: map and query recordings, the query ground truth, two thresholds."""

    name: str
    dir: Path
    map_recording: Path
    query_recording: Path
    query_gt: Path
    thresholds: tuple[Threshold, ...]
    n_query: int
    container: str

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "map": str(self.map_recording),
            "query": str(self.query_recording),
            "query_gt": str(self.query_gt),
            "thresholds": [[t.translation_m, t.rotation_deg] for t in self.thresholds],
            "n_query": self.n_query,
            "container": self.container,
        }


@dataclass(frozen=True)
class Manifest:
    """The accuracy cases, and the ones that are not (name -> why)."""

    path: Path
    sha256: str
    cases: tuple[BenchCase, ...]
    skipped: dict[str, str]

    def case(self, name: str) -> BenchCase:
        for c in self.cases:
            if c.name == name:
                return c
        known = ", ".join(c.name for c in self.cases)
        raise EvalError(f"no accuracy case {name!r}", path=self.path, hint=f"cases: {known}")

    def subset(self, names: Sequence[str] | None) -> Manifest:
        """Only the named cases, in that order (all when ``names`` is empty or None)."""
        chosen = tuple(self.case(n) for n in names) if names else self.cases
        return Manifest(self.path, self.sha256, chosen, self.skipped)


def load_manifest(bench_dir: Path) -> Manifest:
    path = Path(bench_dir) / MANIFEST_NAME
    try:
        raw = path.read_bytes()
        doc = json.loads(raw)
    except FileNotFoundError as err:
        raise EvalError(
            "bench manifest not found", path=path, hint=f"pass --bench-dir or set {BENCH_DIR_ENV}"
        ) from err
    except (OSError, ValueError) as err:
        raise EvalError(f"cannot read the bench manifest: {err}", path=path) from err
    cases_doc = doc.get("cases") if isinstance(doc, dict) else None
    if not isinstance(cases_doc, dict):
        raise EvalError("manifest has no 'cases' object", path=path)
    cases, skipped = [], {}
    for name, entry in sorted(cases_doc.items()):
        reason = _not_accuracy_case(entry)
        if reason:
            skipped[name] = reason
            continue
        cases.append(_case(path, Path(bench_dir) / name, name, entry))
    return Manifest(path, hashlib.sha256(raw).hexdigest(), tuple(cases), skipped)


def _not_accuracy_case(entry: Any) -> str | None:
    if not isinstance(entry, dict):
        return "not an object"
    if not entry.get("thresholds"):
        return "no thresholds (not an accuracy case)"
    files = entry.get("files") or {}
    if not all(k in files for k in ("map", "query", "query_gt")):
        return "no map / query / query_gt files"
    return None


def _case(path: Path, case_dir: Path, name: str, entry: dict[str, Any]) -> BenchCase:
    try:
        ths = entry["thresholds"]
        thresholds = tuple(
            Threshold(float(ths[k][0]), float(ths[k][1])) for k in ("tight", "loose")
        )
        files = entry["files"]
        return BenchCase(
            name=name,
            dir=case_dir,
            map_recording=case_dir / files["map"],
            query_recording=case_dir / files["query"],
            query_gt=case_dir / files["query_gt"],
            thresholds=thresholds,
            n_query=int(entry.get("n_query") or 0),
            container=str(entry.get("container", "")),
        )
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise EvalError(f"case {name!r} is malformed: {err!r}", path=path) from err


def thresholds_for_file(path: Path) -> tuple[str, tuple[Threshold, ...]] | None:
    """(case name, thresholds) when ``path`` is a file of a bench case, found via the manifest
    in the case folder's parent; None otherwise."""
    resolved = Path(path).resolve()
    case_dir = resolved.parent
    manifest_path = case_dir.parent / MANIFEST_NAME
    if not manifest_path.is_file():
        return None
    try:
        manifest = load_manifest(case_dir.parent)
    except EvalError:
        return None
    for case in manifest.cases:
        if case.dir.resolve() == case_dir:
            return case.name, case.thresholds
    return None
