"""Executors: where a campaign's missions run. ``local`` in this process, one after the
other; ``ray`` on a Ray cluster, one task per mission (or per chunk of a long mission).

Both run the same task functions (:mod:`logproc.batch.mission`) with the same torch thread
count, so their outputs are the same. Plug-ins implement :class:`Executor` and are listed in
:data:`EXECUTORS`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from logproc.batch.mission import (
    ChunkDone,
    Failure,
    MapParts,
    MissionJob,
    MissionOutcome,
    MissionPlan,
    failed,
    finish_mission,
    localize_chunk,
    plan_mission,
    run_mission,
)
from logproc.errors import BatchError

OnOutcome = Callable[[MissionOutcome], None]
RAY_HINT = "install it with: pip install 'logproc[ray]' (or pip install 'ray>=2.9'), or use --executor local"


@dataclass(frozen=True)
class ExecutorConfig:
    address: str | None = None  # Ray: a running cluster ("auto", "HOST:6379", "ray://HOST:10001")
    num_cpus: int | None = None  # Ray: size of the local instance started when no address (None: all)
    cpus_per_task: int = 1  # CPUs reserved per task = torch threads in it
    gpus_per_task: float = 0.0  # Ray: GPUs reserved per task (0: Ray hides the GPUs from it)
    max_retries: int = 3  # Ray: retries of a task whose worker died (not of a bad input)
    quiet: bool = False


class Executor(Protocol):
    name: str

    def run(self, jobs: Sequence[MissionJob], parts: MapParts, on_outcome: OnOutcome) -> list[MissionOutcome]:
        """Run every job; call ``on_outcome`` as each finishes; outcomes in ``jobs`` order."""
        ...

    def close(self) -> None: ...


class ExecutorClass(Protocol):
    """What :data:`EXECUTORS` holds: the class, and a cheap check that it can run here."""

    def __call__(self, config: ExecutorConfig) -> Executor: ...

    def check(self) -> None:
        """Raise BatchError (saying how to fix it) when this executor cannot run."""
        ...


def run_job(job: MissionJob, parts: MapParts, *, quiet: bool = True) -> MissionOutcome:
    """A job in this process: whole, or chunk after chunk (the chunked path, sequentially)."""
    if job.chunk_frames <= 0:
        return run_mission(job, parts, quiet=quiet)
    plan = plan_mission(job)
    if isinstance(plan, Failure):
        return failed(job.name, plan)
    chunks = [localize_chunk(job, parts, chunk) for chunk in plan.chunks]
    return finish_mission(job, parts, plan, chunks)


class LocalExecutor:
    """In this process, one mission after the other."""

    name = "local"

    def __init__(self, config: ExecutorConfig) -> None:
        self.config = config

    @staticmethod
    def check() -> None:
        return None

    def run(self, jobs: Sequence[MissionJob], parts: MapParts, on_outcome: OnOutcome) -> list[MissionOutcome]:
        outcomes = []
        for job in jobs:
            outcome = run_job(job, parts, quiet=self.config.quiet)
            on_outcome(outcome)
            outcomes.append(outcome)
        return outcomes

    def close(self) -> None:
        return None


def finish_chunks(job: MissionJob, parts: MapParts, plan: MissionPlan, *chunks: ChunkDone | Failure) -> MissionOutcome:
    """:func:`finish_mission` with the chunks as separate arguments (Ray resolves each)."""
    return finish_mission(job, parts, plan, list(chunks))


class RayExecutor:
    """One Ray task per mission; a chunked mission is a plan task, one task per chunk (in
    parallel) and a finishing task that depends on them. The map parts go into the object
    store once (``ray.put``) and every task reads them from there.

    Tasks retry when their worker dies (``max_retries``); a task's own error comes back as a
    :class:`Failure` value, so a bad input is never retried."""

    name = "ray"

    @staticmethod
    def check() -> None:
        try:
            import ray  # noqa: F401
        except ImportError as err:
            raise BatchError("the ray executor needs Ray, which is not installed", hint=RAY_HINT) from err

    def __init__(self, config: ExecutorConfig) -> None:
        self.check()
        import ray

        self.ray: Any = ray
        self.config = config
        self.map_puts = 0  # how often map parts went into the object store (once per run)
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"logging_level": logging.WARNING if config.quiet else logging.INFO}
            if config.address is None:
                kwargs["num_cpus"] = config.num_cpus
                kwargs["include_dashboard"] = False
            try:
                ray.init(address=config.address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as err:
                where = config.address or "a local instance"
                raise BatchError(
                    f"cannot start or reach Ray ({where}): {err}",
                    hint="start a cluster with `ray start --head` and pass --address HOST:6379 (or omit --address)",
                ) from err
            self._started = True

    def remote(self, fn: Callable[..., Any]) -> Any:
        """``fn`` as a Ray task: its CPUs reserved, retried when its worker dies, never
        retried for an exception it raises (ours come back as values anyway)."""
        return self.ray.remote(
            num_cpus=self.config.cpus_per_task,
            num_gpus=self.config.gpus_per_task,
            max_retries=self.config.max_retries,
            retry_exceptions=False,
        )(fn)

    def run(self, jobs: Sequence[MissionJob], parts: MapParts, on_outcome: OnOutcome) -> list[MissionOutcome]:
        ray = self.ray
        mission_task = self.remote(run_mission)
        plan_task = self.remote(plan_mission)
        chunk_task = self.remote(localize_chunk)
        finish_task = self.remote(finish_chunks)
        parts_ref = ray.put(parts)
        self.map_puts += 1
        pending: dict[Any, tuple[str, MissionJob]] = {}
        for job in jobs:
            if job.chunk_frames > 0:
                pending[plan_task.remote(job)] = ("plan", job)
            else:
                pending[mission_task.remote(job, parts_ref)] = ("mission", job)
        outcomes: dict[str, MissionOutcome] = {}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            kind, job = pending.pop(ref)
            try:
                value = ray.get(ref)
            except Exception as err:  # the worker was lost more than max_retries times
                text = " ".join(str(err).split())[:500]
                value = Failure(f"Ray task lost ({type(err).__name__}): {text}")
            if kind == "plan" and isinstance(value, MissionPlan):
                chunk_refs = [chunk_task.remote(job, parts_ref, chunk) for chunk in value.chunks]
                pending[finish_task.remote(job, parts_ref, value, *chunk_refs)] = ("finish", job)
                continue
            outcome = failed(job.name, value) if isinstance(value, Failure) else value
            outcomes[job.name] = outcome
            on_outcome(outcome)
        return [outcomes[job.name] for job in jobs]

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False


#: executor name -> class (explicit: no discovery)
EXECUTORS: dict[str, ExecutorClass] = {
    "local": LocalExecutor,
    "ray": RayExecutor,
}


def executor_class(name: str) -> ExecutorClass:
    """The registered executor ``name``, checked to be usable here."""
    try:
        cls = EXECUTORS[name]
    except KeyError:
        raise BatchError(f"unknown executor {name!r}", hint=f"use one of: {', '.join(EXECUTORS)}") from None
    cls.check()
    return cls


def make_executor(name: str, config: ExecutorConfig) -> Executor:
    return executor_class(name)(config)
