"""Run a campaign: the map once, then every mission not done yet, then the summary."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from logproc.batch.campaign import Campaign, mission_fingerprint
from logproc.batch.executors import ExecutorConfig, executor_class
from logproc.batch.mission import (
    DONE_MARKER,
    OUTPUT_NAME,
    Failure,
    MissionJob,
    MissionOutcome,
    Spent,
    failed,
    load_map_parts,
    read_marker,
    write_atomic,
)
from logproc.batch.summary import CampaignResult, write_summary
from logproc.errors import BatchError
from logproc.progress import Progress


def prepare_map(campaign: Campaign, *, quiet: bool = False) -> tuple[Path, bool]:
    """The campaign's map folder, built once from the map recording (reused while its
    input and configuration are unchanged). Returns (map_dir, reused)."""
    spec = campaign.map
    if spec.directory is not None:
        return spec.directory, True
    from logproc.mapping.build import build_map

    assert spec.recording is not None
    built = build_map(spec.recording, campaign.out_dir / "map", campaign.recipe, spec.options, quiet=quiet)
    return built.map_dir, built.reused


def run_campaign(
    campaign: Campaign,
    executor: str = "local",
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    chunk_frames: int | None = None,
    overwrite: bool = False,
    quiet: bool = False,
) -> CampaignResult:
    """Localize (and evaluate) every mission of ``campaign``; write OUT_DIR/summary.{md,json}.

    A failed mission is reported and does not stop the others; a mission whose done marker
    holds the same fingerprint is skipped unless ``overwrite``. ``chunk_frames`` overrides
    the campaign's (and the missions') chunk size."""
    # Before the map is built: a missing Ray must not surface after hours of work.
    executor_cls = executor_class(executor)
    if chunk_frames is not None and chunk_frames < 0:
        raise BatchError(f"--chunk-frames must be >= 0, got {chunk_frames}")
    start = time.perf_counter()
    out = campaign.out_dir
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BatchError(f"cannot create the output folder: {err.strerror}", path=out) from err
    map_dir, reused = prepare_map(campaign, quiet=quiet)
    parts = load_map_parts(map_dir)
    outcomes: dict[str, MissionOutcome] = {}
    jobs: list[MissionJob] = []
    for mission in campaign.missions:
        fingerprint = mission_fingerprint(mission, parts.fingerprint, copy_input=campaign.copy_input)
        mission_dir = out / mission.name
        previous = None if overwrite else read_marker(mission_dir, fingerprint)
        if previous is not None:
            outcomes[mission.name] = dataclasses.replace(previous, status="skipped", seconds=0.0, cpu_seconds=0.0)
            continue
        # A marker left from another configuration must not survive a failed rerun.
        (mission_dir / DONE_MARKER).unlink(missing_ok=True)
        jobs.append(
            MissionJob(
                name=mission.name,
                mission=mission.recording,
                recipe=mission.recipe,
                options=mission.options,
                ground_truth=mission.ground_truth,
                out_dir=mission_dir,
                fingerprint=fingerprint,
                chunk_frames=mission.chunk_frames if chunk_frames is None else chunk_frames,
                threads=campaign.cpus_per_task,
                copy_input=campaign.copy_input,
                overwrite=overwrite,
            )
        )
    if jobs:
        config = ExecutorConfig(
            address=address, num_cpus=num_cpus, cpus_per_task=campaign.cpus_per_task,
            gpus_per_task=campaign.gpus_per_task, max_retries=campaign.max_retries, quiet=quiet,
        )
        runner = executor_cls(config)
        try:
            with Progress(f"batch {campaign.name}", total=len(jobs), unit="missions", quiet=quiet) as progress:

                def report(outcome: MissionOutcome) -> None:
                    note = f"{outcome.name}: {outcome.status}"
                    if outcome.status == "done":
                        note += f", {outcome.localized}/{outcome.frames} localized"
                    progress.advance(note=note)

                ran = runner.run(jobs, parts, report)
        finally:
            runner.close()
        for outcome in ran:
            outcomes[outcome.name] = _checked(outcome, out / outcome.name)
    result = CampaignResult(
        name=campaign.name,
        campaign_file=campaign.path,
        out_dir=out,
        executor=executor,
        map_dir=map_dir,
        map_reused=reused,
        outcomes=[outcomes[m.name] for m in campaign.missions],
        wall_s=time.perf_counter() - start,
    )
    write_summary(result)
    return result


def _checked(outcome: MissionOutcome, mission_dir: Path) -> MissionOutcome:
    """Keep a failure's traceback beside its mission; a done mission's output must be
    visible here (on a cluster, OUT_DIR must be on storage every node shares)."""
    if outcome.status == "done" and not (mission_dir / OUTPUT_NAME).is_file():
        outcome = failed(
            outcome.name,
            Failure(
                f"{mission_dir / OUTPUT_NAME}: written by a worker but not visible to the driver "
                "(put the campaign's inputs and out_dir on storage shared by every node)"
            ),
            spent=Spent(outcome.seconds, outcome.cpu_seconds, frozenset(outcome.nodes)), chunks=outcome.chunks,
        )
    if outcome.status == "failed" and outcome.trace:
        write_atomic(mission_dir / "traceback.txt", outcome.trace)
    return outcome
