"""The units of work of a campaign, plain functions any executor can run anywhere.

A whole mission is one call of :func:`run_mission`. A long mission is cut into time ranges
of ``chunk_frames`` frames: :func:`plan_mission` lists its frames, :func:`localize_chunk`
does the per-frame work (decode, enhance, features, retrieval, global matching) of one
chunk, and :func:`finish_mission` merges the chunks in time order and runs the sequential
part (temporal matching, refinement) once over the whole mission, so the output equals the
unchunked run's.

Task functions return a :class:`Failure` instead of raising: a bad input is a result to
report, not a reason for an executor to retry (Ray retries only lost workers).
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import socket
import sys
import time
import traceback
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from logproc import files
from logproc.errors import BatchError, LocalizationError, LogprocError
from logproc.frontend.retrieve import RetrievalIndex
from logproc.geometry import Camera
from logproc.io.recording import ReadOptions
from logproc.localization import run
from logproc.localization.localizer import Localizer
from logproc.localization.run import GlobalPhase, Localization, global_phase
from logproc.mapping.store import Map, open_map, read_map_json
from logproc.recipes import Recipe
from logproc.records import Frame

DONE_MARKER = "done.json"
OUTPUT_NAME = "localized.mcap"


@dataclass(frozen=True)
class MapParts:
    """What every mission task needs of the map (picklable): loaded once, shipped once."""

    the_map: Map
    index: RetrievalIndex
    map_dir: Path
    fingerprint: str  # the map's configuration + input digest: part of each mission's fingerprint


def load_map_parts(map_dir: Path) -> MapParts:
    from logproc.frontend import retrieve

    map_dir = Path(map_dir)
    info = read_map_json(map_dir)
    fingerprint = f"{info.get('fingerprint', '')}:{info.get('input', {}).get('sha256', '')}"
    return MapParts(open_map(map_dir), retrieve.load_retrieval(map_dir / "retrieval.npz"), map_dir, fingerprint)


@dataclass(frozen=True)
class MissionJob:
    """One mission to localize (picklable: it travels to workers)."""

    name: str
    mission: Path
    recipe: Recipe
    options: ReadOptions
    ground_truth: Path | None
    out_dir: Path  # OUT_DIR/<name>: output, eval files, caches, done marker
    fingerprint: str
    chunk_frames: int = 0
    threads: int = 1
    copy_input: bool = False
    overwrite: bool = False

    @property
    def output(self) -> Path:
        return self.out_dir / OUTPUT_NAME

    @property
    def cache_dir(self) -> Path:
        return self.out_dir / "cache"

    @property
    def chunk_cache_dir(self) -> Path:
        # after the chunk size: chunk k holds other frames when N changes
        return self.cache_dir / f"chunks-{self.chunk_frames}"


@dataclass(frozen=True)
class Failure:
    """A task's error as a value. ``trace`` only for unexpected (non-LogprocError) errors."""

    message: str
    trace: str | None = None


@dataclass(frozen=True)
class MissionOutcome:
    """One row of the campaign summary."""

    name: str
    status: str  # done | failed | skipped
    frames: int = 0
    counts: dict[str, int] = field(default_factory=dict)  # per LocalizationStatus value
    recall: list[dict[str, float]] | None = None  # translation_m, rotation_deg, recall
    seconds: float = 0.0  # worker seconds of this run, summed over its tasks (0 when skipped)
    cpu_seconds: float = 0.0  # CPU seconds of those tasks (steadier than wall on a busy machine)
    chunks: int = 0  # 0: localized whole
    nodes: list[str] = field(default_factory=list)  # where its tasks ran (see worker_node)
    error: str | None = None
    trace: str | None = None
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def localized(self) -> int:
        return self.frames - self.counts.get("failed", 0)

    def to_dict(self) -> dict[str, Any]:
        doc = dataclasses.asdict(self)
        doc.pop("trace")
        doc["localized"] = self.localized
        return doc

    @staticmethod
    def from_dict(doc: dict[str, Any]) -> MissionOutcome:
        names = {f.name for f in dataclasses.fields(MissionOutcome)}
        return MissionOutcome(**{k: v for k, v in doc.items() if k in names})


def worker_node() -> str:
    """The host a task runs on, and under Ray its node (two raylets on one host are two)."""
    host = socket.gethostname()
    ray = sys.modules.get("ray")  # imported only where a Ray worker runs the task
    if ray is not None and ray.is_initialized():
        return f"{host}/ray:{ray.get_runtime_context().get_node_id()[:8]}"
    return host


@dataclass(frozen=True)
class Spent:
    """Wall and CPU seconds of task work, and the nodes it ran on."""

    seconds: float = 0.0
    cpu_seconds: float = 0.0
    nodes: frozenset[str] = frozenset()

    def __add__(self, other: Spent) -> Spent:
        return Spent(self.seconds + other.seconds, self.cpu_seconds + other.cpu_seconds, self.nodes | other.nodes)


class Stopwatch:
    """Durations only (perf_counter, process_time): no wall-clock time reaches an output."""

    def __init__(self) -> None:
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    def spent(self) -> Spent:
        return Spent(time.perf_counter() - self.wall0, time.process_time() - self.cpu0, frozenset([worker_node()]))


def failed(name: str, failure: Failure, *, spent: Spent | None = None, chunks: int = 0) -> MissionOutcome:
    spent = spent or Spent()
    return MissionOutcome(
        name, "failed", seconds=spent.seconds, cpu_seconds=spent.cpu_seconds, chunks=chunks,
        nodes=sorted(spent.nodes), error=failure.message, trace=failure.trace,
    )


def failure_of(err: BaseException) -> Failure:
    if isinstance(err, LogprocError):
        return Failure(err.one_line())
    # A bug or a library error: keep its traceback for the mission's folder.
    text = " ".join(f"{type(err).__name__}: {err}".split())
    return Failure(text, "".join(traceback.format_exception(err)))


# --- chunks -------------------------------------------------------------------------------


@dataclass(frozen=True)
class ChunkSpec:
    """A time range ``[start_ns, end_ns)`` of log_time (None: the mission's own bound) and the
    frames it holds, ``(log_time_ns, stamp_ns)`` with their intrinsics, as the whole-mission
    read yields them."""

    index: int
    start_ns: int | None
    end_ns: int | None
    frames: tuple[tuple[int, int], ...]
    cameras: tuple[Camera | None, ...]


@dataclass(frozen=True)
class MissionPlan:
    chunks: tuple[ChunkSpec, ...]
    spent: Spent

    @property
    def frames(self) -> int:
        return sum(len(c.frames) for c in self.chunks)


@dataclass(frozen=True)
class ChunkDone:
    phase: GlobalPhase
    spent: Spent


def cut_chunks(
    frames: Sequence[tuple[int, int, Camera | None]], chunk_frames: int,
    start_ns: int | None = None, end_ns: int | None = None,
) -> tuple[ChunkSpec, ...]:
    """Runs of ``chunk_frames`` frames ``(log_time_ns, stamp_ns, camera)`` as time ranges.

    A range is on log_time, so a cut never falls between two frames of the same log_time
    (such a chunk grows by a frame or two)."""
    if chunk_frames < 1:
        raise BatchError(f"chunk_frames must be >= 1, got {chunk_frames}")
    starts = [0]
    i = chunk_frames
    while i < len(frames):
        while i < len(frames) and frames[i][0] == frames[i - 1][0]:
            i += 1
        if i >= len(frames):
            break
        starts.append(i)
        i += chunk_frames
    bounds = [*starts, len(frames)]
    chunks = []
    for k, (a, b) in enumerate(itertools.pairwise(bounds)):
        part = frames[a:b]
        chunks.append(
            ChunkSpec(
                index=k,
                start_ns=start_ns if k == 0 else part[0][0],
                end_ns=end_ns if b == len(frames) else frames[b][0],
                frames=tuple((f[0], f[1]) for f in part),
                cameras=tuple(f[2] for f in part),
            )
        )
    return tuple(chunks)


def chunk_options(options: ReadOptions, chunk: ChunkSpec) -> ReadOptions:
    # Decimation restarts with every open recording: read all frames of the range and keep
    # the planned ones instead (see planned_frames).
    return dataclasses.replace(
        options, start_ns=chunk.start_ns, end_ns=chunk.end_ns, every_nth=1, max_rate_hz=None
    )


def planned_frames(frames: Iterable[Frame], chunk: ChunkSpec, mission: Path) -> Iterator[Frame]:
    """The chunk's planned frames, in order, with the intrinsics the whole-mission read gives
    them (a chunk's reader starts from the recording's first camera-info message)."""
    planned = iter(zip(chunk.frames, chunk.cameras, strict=True))
    want = next(planned, None)
    for frame in frames:
        if want is None:
            return
        key, camera = want
        if (frame.log_time_ns, frame.stamp_ns) != key:
            continue
        if frame.camera != camera:
            frame = dataclasses.replace(frame, camera=camera)
        yield frame
        want = next(planned, None)
    if want is not None:
        raise LocalizationError(
            f"chunk {chunk.index}: the frame at log_time {want[0][0]} ns is gone on rereading",
            path=mission, hint="was the recording changed while the campaign ran? rerun it",
        )


# --- the task functions -------------------------------------------------------------------


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run with ``n`` torch threads: local and Ray runs use the same count, so that their
    floating-point results are the same bit for bit."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        with warnings.catch_warnings():
            # Arrays from Ray's object store (the shipped map) are read-only by design and
            # never written: torch.from_numpy's warning about them is noise in every worker.
            warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
            yield
    finally:
        torch.set_num_threads(before)


def localizer(job: MissionJob, parts: MapParts) -> Localizer:
    return Localizer.from_parts(
        job.recipe, parts.the_map, parts.index, mission=job.mission, cache_dir=job.cache_dir, quiet=True
    )


def run_mission(job: MissionJob, parts: MapParts, quiet: bool = True) -> MissionOutcome:
    """Localize (and evaluate) a whole mission: what ``logproc localize`` does, from parts."""
    watch = Stopwatch()
    try:
        with torch_threads(job.threads):
            job.cache_dir.mkdir(parents=True, exist_ok=True)
            loc = localizer(job, parts)
            cache_path = job.cache_dir / loc.feature_cache_name()
            with job.options.open(job.mission) as rec, loc.feature_cache(cache_path, overwrite=job.overwrite) as cache:
                phase = global_phase(loc, rec.frames(), cache, mission=job.mission, quiet=quiet)
                phase.read = rec.report()
            result = _finish(job, parts, loc, [phase], quiet=quiet)
            return complete(job, result, watch.spent(), chunks=0)
    except Exception as err:
        return failed(job.name, failure_of(err), spent=watch.spent())


def _finish(job: MissionJob, parts: MapParts, loc: Localizer, phases: Sequence[GlobalPhase], *, quiet: bool) -> Localization:
    return run.finish_mission(
        loc, phases, mission=job.mission, options=job.options, output=job.output, map_dir=parts.map_dir,
        copy_input=job.copy_input, quiet=quiet,
    )


def plan_mission(job: MissionJob) -> MissionPlan | Failure:
    """The mission's frames cut into chunks. The reader has no stamps-only pass, so this
    decodes each frame once (milliseconds a frame, against seconds to localize it)."""
    watch = Stopwatch()
    try:
        with job.options.open(job.mission) as rec:
            frames = [(f.log_time_ns, f.stamp_ns, f.camera) for f in rec.frames()]
        chunks = cut_chunks(frames, job.chunk_frames, job.options.start_ns, job.options.end_ns)
        return MissionPlan(chunks, watch.spent())
    except Exception as err:
        return failure_of(err)


def localize_chunk(job: MissionJob, parts: MapParts, chunk: ChunkSpec) -> ChunkDone | Failure:
    """The per-frame work of one chunk; its features go to the chunk's own HDF5 file."""
    watch = Stopwatch()
    try:
        with torch_threads(job.threads):
            job.chunk_cache_dir.mkdir(parents=True, exist_ok=True)
            loc = localizer(job, parts)
            cache_path = job.chunk_cache_dir / loc.feature_cache_name(chunk=chunk.index)
            with chunk_options(job.options, chunk).open(job.mission) as rec, loc.feature_cache(
                cache_path, overwrite=job.overwrite
            ) as cache:
                phase = global_phase(
                    loc, planned_frames(rec.frames(), chunk, job.mission), cache, mission=job.mission, quiet=True
                )
                phase.read = rec.report()
        return ChunkDone(phase, watch.spent())
    except Exception as err:
        return failure_of(err)


def finish_mission(
    job: MissionJob, parts: MapParts, plan: MissionPlan, chunks: Sequence[ChunkDone | Failure]
) -> MissionOutcome:
    """Merge the chunks (time order), run temporal matching + refinement once, write, evaluate."""
    watch = Stopwatch()
    before = plan.spent
    for c in chunks:
        before = before + c.spent if isinstance(c, ChunkDone) else before
    for k, chunk in enumerate(chunks):
        if isinstance(chunk, Failure):
            return failed(job.name, Failure(f"chunk {k}: {chunk.message}", chunk.trace), spent=before, chunks=len(chunks))
    done = [c for c in chunks if isinstance(c, ChunkDone)]
    try:
        with torch_threads(job.threads):
            result = _finish(job, parts, localizer(job, parts), [c.phase for c in done], quiet=True)
            return complete(job, result, before + watch.spent(), chunks=len(chunks))
    except Exception as err:
        return failed(job.name, failure_of(err), spent=before + watch.spent(), chunks=len(chunks))


def complete(job: MissionJob, result: Localization, spent: Spent, *, chunks: int) -> MissionOutcome:
    """Evaluate against the ground truth (if any), then write the done marker last."""
    recall = None
    if job.ground_truth is not None:
        from logproc.eval.files import evaluate_files

        evaluate_files(result.output, job.ground_truth, job.out_dir)
        doc = json.loads((job.out_dir / "eval.json").read_text())
        recall = [
            {"translation_m": r["translation_m"], "rotation_deg": r["rotation_deg"], "recall": r["recall"]}
            for r in doc["recall"]
        ]
    outcome = MissionOutcome(
        job.name, "done", frames=result.num_frames, counts=dict(result.counts), recall=recall,
        seconds=spent.seconds, cpu_seconds=spent.cpu_seconds, chunks=chunks, nodes=sorted(spent.nodes),
        timings_s=dict(result.timings_s),
    )
    write_marker(job, outcome)
    return outcome


# --- done markers -------------------------------------------------------------------------


def write_marker(job: MissionJob, outcome: MissionOutcome) -> None:
    doc = {"fingerprint": job.fingerprint, "output": OUTPUT_NAME, "outcome": outcome.to_dict()}
    write_atomic(job.out_dir / DONE_MARKER, json.dumps(doc, indent=1, sort_keys=True) + "\n")


def read_marker(out_dir: Path, fingerprint: str) -> MissionOutcome | None:
    """The recorded outcome when the mission was done with this fingerprint and its output
    is still there; None otherwise (it must run)."""
    try:
        doc = json.loads((out_dir / DONE_MARKER).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(doc, dict) or doc.get("fingerprint") != fingerprint:
        return None
    if not (out_dir / str(doc.get("output", OUTPUT_NAME))).is_file():
        return None
    try:
        return MissionOutcome.from_dict(dict(doc["outcome"]))
    except (KeyError, TypeError, ValueError):
        return None


def write_atomic(path: Path, text: str) -> None:
    """Write through a temporary file in the same folder and a rename (mode 0644)."""
    try:
        files.write_atomic(path, text)
    except OSError as err:
        raise BatchError(f"cannot write: {err.strerror}", path=path) from err
