"""The benchmark runner: configurations x bench cases -> one results table.

A configuration is the ground truth itself (``gt``), a pose file or output recording per case
(``file:PATTERN``, ``{case}`` replaced by the case name) or a recipe (``recipes/NAME.toml``,
run through :func:`logproc.bench.case.run_case`). Each
configuration x case runs in its own process (:mod:`logproc.bench.worker`), which isolates
failures and gives its peak memory (``ru_maxrss`` of the child, from ``os.wait4``).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from logproc.errors import EvalError, RecipeError
from logproc.eval.manifest import BenchCase, Manifest
from logproc.eval.report import write_json, write_markdown
from logproc.progress import Progress
from logproc.provenance import versions

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_RECIPES_DIR = REPO_ROOT / "recipes"
DEFAULT_RESULTS = REPO_ROOT / "benchmarks" / "results" / "eval_bench.json"
DEFAULT_WORK_DIR = REPO_ROOT / "benchmarks" / "results" / "tmp" / "bench"
#: Stage name under which the worker times the scoring itself.
EVAL_STAGE = "eval"


@dataclass(frozen=True)
class CaseOutput:
    """What a configuration produced for a case: the estimate file and per-stage seconds."""

    estimate: Path
    timings_s: dict[str, float] = field(default_factory=dict)


class Configuration(Protocol):
    """Something that produces an estimate for a bench case."""

    @property
    def name(self) -> str: ...

    @property
    def kind(self) -> str: ...

    def run(self, case: BenchCase, work_dir: Path, *, quiet: bool) -> CaseOutput: ...


@dataclass(frozen=True)
class GtConfiguration:
    """The ground truth scored against itself: checks the scoring and the data (100 %)."""

    name: str = "gt"
    kind: str = "gt"

    def run(self, case: BenchCase, work_dir: Path, *, quiet: bool) -> CaseOutput:
        return CaseOutput(case.query_gt)


@dataclass(frozen=True)
class FileConfiguration:
    """A given estimate per case: ``file:PATTERN`` with ``{case}`` in the pattern."""

    name: str
    kind: str = "file"

    @property
    def pattern(self) -> str:
        return self.name.removeprefix("file:")

    def run(self, case: BenchCase, work_dir: Path, *, quiet: bool) -> CaseOutput:
        path = Path(self.pattern.replace("{case}", case.name)).expanduser()
        if not path.exists():
            raise EvalError(
                "estimate file not found", path=path, hint=f"configuration {self.name!r}"
            )
        return CaseOutput(path)


@dataclass(frozen=True)
class RecipeConfiguration:
    """A pipeline recipe: map + localize through :func:`logproc.bench.case.run_case`."""

    name: str
    recipe: str  # what run_case gets: the preset name, or a path outside recipes/
    kind: str = "recipe"

    def run(self, case: BenchCase, work_dir: Path, *, quiet: bool) -> CaseOutput:
        from logproc.bench.case import run_case

        # Recipes that differ only after mapping share the case's map (named by its config).
        maps = work_dir.parent.parent / "_maps" / case.name
        run = run_case(case.map_recording, case.query_recording, self.recipe, work_dir, quiet=quiet, map_root=maps)
        return CaseOutput(Path(run.output), {k: float(v) for k, v in run.timings_s.items()})


#: Configuration kinds: name prefix -> factory (name, recipes_dir). Explicit, no discovery.
CONFIGURATION_KINDS: dict[str, Callable[[str, Path], Configuration]] = {
    "gt": lambda name, _dir: GtConfiguration(),
    "file": lambda name, _dir: FileConfiguration(name),
    "recipe": lambda name, recipes_dir: RecipeConfiguration(name, recipe_source(name, recipes_dir)),
}


def recipe_source(name: str, recipes_dir: Path) -> str:
    """The recipe file for ``name``: the one in ``recipes_dir``, else the packaged preset (so
    that ``--recipes-dir`` adds candidates beside ``default`` and the other presets)."""
    path = Path(recipes_dir) / f"{name}.toml"
    return str(path) if Path(recipes_dir) != DEFAULT_RECIPES_DIR and path.is_file() else name


def recipe_names(recipes_dir: Path) -> list[str]:
    """The recipes present now in ``recipes_dir`` (``recipes/*.toml``): configurations appear
    with their files."""
    return sorted(p.stem for p in Path(recipes_dir).glob("*.toml"))


def known_recipes(recipes_dir: Path) -> list[str]:
    """The recipes in ``recipes_dir`` and the packaged presets."""
    return sorted({*recipe_names(recipes_dir), *recipe_names(DEFAULT_RECIPES_DIR)})


def kind_of(name: str, recipes_dir: Path) -> str:
    if name == "gt":
        return "gt"
    if name.startswith("file:"):
        return "file"
    if name in known_recipes(recipes_dir):
        return "recipe"
    known = ", ".join(["gt", "file:PATTERN", *known_recipes(recipes_dir)])
    raise RecipeError(
        f"unknown configuration {name!r}", path=recipes_dir, hint=f"configurations: {known}"
    )


def resolve_configuration(name: str, recipes_dir: Path = DEFAULT_RECIPES_DIR) -> Configuration:
    return CONFIGURATION_KINDS[kind_of(name, recipes_dir)](name, recipes_dir)


def expand_configurations(names: Sequence[str], recipes_dir: Path) -> list[str]:
    """``all`` = gt + every recipe; ``recipes`` = every recipe; others as given (checked)."""
    out: list[str] = []
    for name in names:
        if name == "all":
            expanded = ["gt", *recipe_names(recipes_dir)]
        elif name == "recipes":
            expanded = recipe_names(recipes_dir)
        else:
            kind_of(name, recipes_dir)
            expanded = [name]
        out += [n for n in expanded if n not in out]
    return out


# --- one run -----------------------------------------------------------------------------


@dataclass
class RunResult:
    """One configuration x case. ``within`` counts GT frames within each threshold."""

    config: str
    case: str
    ok: bool
    error: str = ""
    n_gt: int = 0
    n_matched: int = 0
    within: list[int] = field(default_factory=list)
    translation_median_m: float = math.nan
    rotation_median_deg: float = math.nan
    timings_s: dict[str, float] = field(default_factory=dict)
    peak_rss_mib: float = math.nan
    wall_s: float = math.nan
    translation_errors_m: list[float] = field(default_factory=list)
    rotation_errors_deg: list[float] = field(default_factory=list)
    report: str = ""

    def recall(self, k: int) -> float:
        return self.within[k] / self.n_gt if self.ok and self.n_gt else math.nan

    def wrong(self) -> float:
        """Share of GT frames reported localized but outside the loosest threshold: the
        confident mistakes that make an annotated recording untrustworthy."""
        return (self.n_matched - self.within[-1]) / self.n_gt if self.ok and self.n_gt and self.within else math.nan

    def to_dict(self) -> dict[str, Any]:
        doc = dict(self.__dict__)
        for key in ("translation_median_m", "rotation_median_deg", "peak_rss_mib", "wall_s"):
            doc[key] = _none_if_nan(doc[key])
        doc["recall"] = [_none_if_nan(self.recall(k)) for k in range(len(self.within))]
        doc["wrong"] = _none_if_nan(self.wrong())
        return doc


def _none_if_nan(x: float) -> float | None:
    return None if not math.isfinite(x) else x


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "config"


def run_one(
    config: str,
    case: BenchCase,
    *,
    recipes_dir: Path,
    work_dir: Path,
    plots: bool,
    timeout_s: float,
    quiet: bool,
) -> RunResult:
    """Run ``config`` on ``case`` in a child process; never raises for a failed run."""
    work_dir.mkdir(parents=True, exist_ok=True)
    spec_path = work_dir / "spec.json"
    result_path = work_dir / "result.json"
    log_path = work_dir / "run.log"
    result_path.unlink(missing_ok=True)
    spec = {
        "config": config,
        "recipes_dir": str(recipes_dir),
        "case": case.to_dict() | {"dir": str(case.dir)},
        "work_dir": str(work_dir),
        "result": str(result_path),
        "plots": plots,
        "quiet": quiet,
    }
    write_json(spec_path, spec)
    cmd = [sys.executable, "-m", "logproc.bench.worker", str(spec_path)]
    start = time.perf_counter()
    with log_path.open("wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        status, maxrss_kib, timed_out = _wait(proc, timeout_s)
    wall = time.perf_counter() - start
    res = RunResult(config=config, case=case.name, ok=False, wall_s=wall,
                    peak_rss_mib=maxrss_kib / 1024.0 if maxrss_kib else math.nan)
    doc: dict[str, Any] = {}
    if result_path.is_file():
        try:
            doc = json.loads(result_path.read_text())
        except (OSError, ValueError):
            doc = {}
    if timed_out:
        res.error = f"timed out after {timeout_s:g} s"
    elif not doc.get("ok"):
        res.error = str(doc.get("error") or _last_line(log_path) or f"worker exit status {status}")
    else:
        _fill_from_result(res, doc)
    return res


def _fill_from_result(res: RunResult, doc: Mapping[str, Any]) -> None:
    """A successful worker's ``result.json`` into ``res`` (peak: the larger of what the parent
    measured and what the worker reports for itself and its children)."""
    res.ok = True
    res.n_gt = int(doc["n_gt"])
    res.n_matched = int(doc["n_matched"])
    res.within = [int(w) for w in doc["within"]]
    res.translation_median_m = _nan_if_none(doc["translation_median_m"])
    res.rotation_median_deg = _nan_if_none(doc["rotation_median_deg"])
    res.timings_s = {k: float(v) for k, v in doc["timings_s"].items()}
    res.translation_errors_m = [float(v) for v in doc["translation_errors_m"]]
    res.rotation_errors_deg = [float(v) for v in doc["rotation_errors_deg"]]
    res.report = str(doc.get("report", ""))
    # The worker's own children (if the pipeline spawns any) count towards the peak.
    reported = max(float(doc.get("children_maxrss_kib", 0)), float(doc.get("self_maxrss_kib", 0))) / 1024.0
    if reported > (res.peak_rss_mib if math.isfinite(res.peak_rss_mib) else 0.0):
        res.peak_rss_mib = reported


def collect_bench(
    manifest: Manifest,
    configs: Sequence[str],
    *,
    cases: Sequence[str] | None = None,
    recipes_dir: Path = DEFAULT_RECIPES_DIR,
    work_dir: Path = DEFAULT_WORK_DIR,
) -> BenchResults:
    """The results of runs already in ``work_dir`` (e.g. of a bench that was stopped), running
    nothing; a configuration x case without a finished run is a row with that error."""
    subset = manifest.subset(cases)
    runs: list[RunResult] = []
    for config in configs:
        for case in subset.cases:
            res = RunResult(config=config, case=case.name, ok=False)
            path = run_dir(work_dir, config, case) / "result.json"
            try:
                doc = json.loads(path.read_text())
            except (OSError, ValueError):
                doc = {}
            if doc.get("ok"):
                _fill_from_result(res, doc)
                if "self_maxrss_kib" not in doc:  # older workers: their own peak is unknown
                    res.peak_rss_mib = math.nan
            else:
                res.error = str(doc.get("error") or "not run (no result.json)")
            runs.append(res)
    return BenchResults(subset, list(configs), runs, Path(recipes_dir))


def run_dir(work_dir: Path, config: str, case: BenchCase) -> Path:
    """The folder of one configuration x case run."""
    return Path(work_dir) / _safe(config) / case.name


def _nan_if_none(x: Any) -> float:
    return math.nan if x is None else float(x)


def _wait(proc: subprocess.Popen[bytes], timeout_s: float) -> tuple[int, int, bool]:
    """Wait for the child with ``os.wait4`` (its own rusage): (status, maxrss KiB, timed out)."""
    deadline = time.monotonic() + timeout_s
    timed_out = False
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid == proc.pid:
            break
        if time.monotonic() > deadline and not timed_out:
            timed_out = True
            proc.kill()
            pid, status, usage = os.wait4(proc.pid, 0)
            break
        time.sleep(0.05)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, int(usage.ru_maxrss), timed_out


def _last_line(path: Path) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1].strip() if lines else ""


# --- the whole bench ---------------------------------------------------------------------


@dataclass
class BenchResults:
    manifest: Manifest
    configs: list[str]
    runs: list[RunResult]
    recipes_dir: Path

    def stages(self) -> list[str]:
        """Stage names in first-seen order; ``eval`` last, ``total`` not included."""
        names: list[str] = []
        for run in self.runs:
            names += [k for k in run.timings_s if k not in names and k not in ("total", EVAL_STAGE)]
        return [*names, EVAL_STAGE]

    def pooled(self, config: str) -> dict[str, Any]:
        """One configuration over all cases: recall pooled over every GT frame (a failed run's
        frames count as failures), medians over the pooled per-frame errors."""
        runs = [r for r in self.runs if r.config == config]
        n_thresholds = 2
        n_gt = 0
        matched = 0
        within = [0] * n_thresholds
        t_err: list[float] = []
        r_err: list[float] = []
        seconds: dict[str, float] = {}
        frames_timed = 0
        for run in runs:
            case = self.manifest.case(run.case)
            if not run.ok:
                n_gt += case.n_query
                continue
            n_gt += run.n_gt
            matched += run.n_matched
            within = [w + rw for w, rw in zip(within, run.within, strict=True)]
            t_err += run.translation_errors_m
            r_err += run.rotation_errors_deg
            frames_timed += run.n_gt
            for k, v in run.timings_s.items():
                seconds[k] = seconds.get(k, 0.0) + v
        peaks = [r.peak_rss_mib for r in runs if math.isfinite(r.peak_rss_mib)]
        return {
            "config": config,
            "cases": len(runs),
            "failed_runs": sum(not r.ok for r in runs),
            "n_gt": n_gt,
            "within": within,
            "recall": [w / n_gt if n_gt else math.nan for w in within],
            "wrong": (matched - within[-1]) / n_gt if n_gt else math.nan,
            "translation_median_m": _median(t_err),
            "rotation_median_deg": _median(r_err),
            "seconds_per_frame": {k: v / frames_timed for k, v in seconds.items()} if frames_timed else {},
            "peak_rss_mib": max(peaks) if peaks else math.nan,
        }

    def table(self) -> str:
        """The paper-style table: a pooled row per configuration, then its cases."""
        stages = self.stages()
        header = ["configuration", "case", "GT frames", "tight %", "loose %", "wrong %", "median t (m)",
                  "median R (°)", *(f"{s} s/frame" for s in stages), "total s/frame",
                  "peak MiB", "note"]
        rows: list[list[str]] = []
        for config in self.configs:
            p = self.pooled(config)
            note = f"{p['failed_runs']} of {p['cases']} runs failed" if p["failed_runs"] else ""
            rows.append(
                [f"**{config}**", "all", str(p["n_gt"]), *(_pct(r) for r in p["recall"]), _pct(p["wrong"]),
                 _num(p["translation_median_m"], 4), _num(p["rotation_median_deg"], 3),
                 *_per_frame(p["seconds_per_frame"], stages), _num(p["peak_rss_mib"], 0), note]
            )
            for run in (r for r in self.runs if r.config == config):
                spf = {k: v / run.n_gt for k, v in run.timings_s.items()} if run.ok and run.n_gt else {}
                rows.append(
                    ["", run.case, str(run.n_gt) if run.ok else "–",
                     _pct(run.recall(0)), _pct(run.recall(1)), _pct(run.wrong()),
                     _num(run.translation_median_m, 4), _num(run.rotation_median_deg, 3),
                     *_per_frame(spf, stages), _num(run.peak_rss_mib, 0),
                     "" if run.ok else f"error: {run.error}"]
                )
        lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in rows]
        foot = ("tight / loose: each case's thresholds from the manifest ((0.03 D, 5°), (0.15 D, "
                "15°), D = scene scale); % of ALL GT frames (no estimate = failure); wrong = reported "
                "localized but outside loose; 'all' pools "
                "the frames of every case; s/frame = stage seconds / query frames; total = "
                "pipeline total (its 'total', else the sum of its '*_total' entries, else of its stages) + eval; peak = max RSS of the run's process.")
        return "\n".join(lines) + "\n\n" + foot + "\n"

    def to_dict(self) -> dict[str, Any]:
        pooled = []
        for config in self.configs:
            p = self.pooled(config)
            p["recall"] = [_none_if_nan(r) for r in p["recall"]]
            for key in ("wrong", "translation_median_m", "rotation_median_deg", "peak_rss_mib"):
                p[key] = _none_if_nan(p[key])
            pooled.append(p)
        return {
            "format": 1,
            "bench_manifest": str(self.manifest.path),
            "bench_manifest_sha256": self.manifest.sha256,
            "recipes_dir": str(self.recipes_dir),
            "configs": self.configs,
            "cases": [c.to_dict() for c in self.manifest.cases],
            "skipped_cases": self.manifest.skipped,
            "versions": versions() | {"python": sys.version.split()[0]},
            "pooled": pooled,
            "runs": [r.to_dict() for r in self.runs],
        }


def _per_frame(spf: dict[str, float], stages: list[str]) -> list[str]:
    cells = [_num(spf[s], 4) if s in spf else "–" for s in stages]
    if not spf:
        return [*cells, "–"]
    return [*cells, _num(pipeline_total(spf) + spf.get(EVAL_STAGE, 0.0), 4)]


def pipeline_total(timings: dict[str, float]) -> float:
    """The pipeline's own seconds: its ``total``, else the sum of its ``*_total`` entries
    (``map_total`` + ``localize_total``), else the sum of its stages; ``eval`` excluded."""
    pipeline = {k: v for k, v in timings.items() if k != EVAL_STAGE}
    if "total" in pipeline:
        return pipeline["total"]
    subtotals = [v for k, v in pipeline.items() if k.endswith("_total")]
    return sum(subtotals) if subtotals else sum(pipeline.values())


def _median(values: list[float]) -> float:
    finite = sorted(v for v in values if math.isfinite(v))
    if not finite:
        return math.nan
    mid = len(finite) // 2
    return finite[mid] if len(finite) % 2 else 0.5 * (finite[mid - 1] + finite[mid])


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{100.0 * x:.1f}"


def _num(x: float, digits: int) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f}"


def run_bench(
    manifest: Manifest,
    configs: Sequence[str],
    *,
    cases: Sequence[str] | None = None,
    recipes_dir: Path = DEFAULT_RECIPES_DIR,
    work_dir: Path = DEFAULT_WORK_DIR,
    plots: bool = False,
    overwrite: bool = False,
    timeout_s: float = 3600.0,
    quiet: bool = False,
) -> BenchResults:
    """Every configuration on every (chosen) case, one child process each, in order."""
    subset = manifest.subset(cases)
    if not subset.cases:
        raise EvalError("the bench has no accuracy case", path=manifest.path)
    runs: list[RunResult] = []
    with Progress("bench", total=len(configs) * len(subset.cases), quiet=quiet, unit="runs") as progress:
        for config in configs:
            for case in subset.cases:
                folder = run_dir(work_dir, config, case)
                if overwrite and folder.exists():
                    shutil.rmtree(folder)
                res = run_one(config, case, recipes_dir=recipes_dir, work_dir=folder,
                              plots=plots, timeout_s=timeout_s, quiet=True)
                runs.append(res)
                note = (f"{config} x {case.name}: tight {_pct(res.recall(0))} %"
                        if res.ok else f"{config} x {case.name}: error: {res.error}")
                progress.advance(note=note)
    return BenchResults(subset, list(configs), runs, Path(recipes_dir))


def write_results(results: BenchResults, path: Path) -> tuple[Path, Path]:
    """The JSON results and the table (``.md`` beside it)."""
    path = Path(path)
    write_json(path, results.to_dict())
    md = path.with_suffix(".md")
    write_markdown(md, results.table())
    return path, md
