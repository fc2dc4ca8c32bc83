"""Many missions and long missions: campaigns run by an executor (in-process or on Ray).

``load_campaign(FILE.toml)`` -> :class:`Campaign`; ``run_campaign(campaign, "local" | "ray")``
localizes (and evaluates) every mission against one map and writes ``OUT_DIR/<mission>/``
plus ``OUT_DIR/summary.{md,json}``. Ray is optional (``pip install 'logproc[ray]'``): it is
imported only by the ``ray`` executor.
"""

from __future__ import annotations

from logproc.batch.campaign import (
    Campaign,
    MapSpec,
    MissionSpec,
    load_campaign,
    mission_fingerprint,
)
from logproc.batch.executors import (
    EXECUTORS,
    Executor,
    ExecutorConfig,
    LocalExecutor,
    RayExecutor,
    make_executor,
)
from logproc.batch.mission import MapParts, MissionJob, MissionOutcome, cut_chunks, load_map_parts
from logproc.batch.runner import run_campaign
from logproc.batch.summary import CampaignResult, summary_markdown

__all__ = [
    "EXECUTORS",
    "Campaign",
    "CampaignResult",
    "Executor",
    "ExecutorConfig",
    "LocalExecutor",
    "MapParts",
    "MapSpec",
    "MissionJob",
    "MissionOutcome",
    "MissionSpec",
    "RayExecutor",
    "cut_chunks",
    "load_campaign",
    "load_map_parts",
    "make_executor",
    "mission_fingerprint",
    "run_campaign",
    "summary_markdown",
]
