"""Read an .rrd back with Rerun's own API (``rerun.chunk.RrdReader``) and summarise it.

Used by the tests and ``benchmarks/viz_check.py`` to check what a recording holds: which
entities, how many rows, which components, and the range of each timeline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from logproc.errors import VizError


@dataclass
class EntitySummary:
    """What one entity holds: row counts (static / on timelines), components, timelines."""

    path: str
    static_rows: int = 0
    temporal_rows: int = 0
    components: set[str] = field(default_factory=set)
    timelines: set[str] = field(default_factory=set)


@dataclass
class RrdSummary:
    """An .rrd's recording store, by entity; ``timeline_ranges`` are (min, max) as int64.

    Timestamps are ns since the epoch, sequences their integers.
    """

    application_id: str
    recording_id: str
    entities: dict[str, EntitySummary]
    timeline_ranges: dict[str, tuple[int, int]]
    num_blueprints: int
    _chunks: list[Any] = field(default_factory=list, repr=False)

    def values(self, entity: str, component: str) -> list[Any]:
        """Every row of ``component`` (e.g. ``"Points3D:positions"``) of ``entity``, as Python
        lists, static rows first, then temporal rows in file order."""
        entity = _norm(entity)
        static: list[Any] = []
        temporal: list[Any] = []
        for chunk in self._chunks:
            if _norm(chunk.entity_path) != entity:
                continue
            batch = chunk.to_record_batch()
            if component not in batch.schema.names:
                continue
            rows = batch.column(component).to_pylist()
            (static if chunk.is_static else temporal).extend(r for r in rows if r is not None)
        return static + temporal

    def array(self, entity: str, component: str) -> np.ndarray[Any, Any]:
        """All instances of ``component`` over every row, stacked: e.g. positions (N, 3)."""
        rows = self.values(entity, component)
        items = [item for row in rows for item in (row if isinstance(row, list) else [row])]
        return np.asarray(items, dtype=np.float64)

    def times(self, entity: str, timeline: str, component: str | None = None) -> list[int]:
        """The ``timeline`` values (int64) of the temporal rows of ``entity`` (those holding
        ``component``, when given), sorted."""
        entity = _norm(entity)
        out: list[int] = []
        for chunk in self._chunks:
            if _norm(chunk.entity_path) != entity or chunk.is_static:
                continue
            batch = chunk.to_record_batch()
            if timeline not in batch.schema.names:
                continue
            if component is None:
                out.extend(_as_int64(batch.column(timeline)))
            elif component in batch.schema.names:
                keep = [v is not None for v in batch.column(component).to_pylist()]
                times = _int64_values(batch.column(timeline))
                out.extend(t for t, k in zip(times, keep, strict=True) if k and t is not None)
        return sorted(out)


def _norm(path: str) -> str:
    return path.strip("/")


def _int64_values(column: Any) -> list[int | None]:
    """A timeline column as int64 values (timestamps as ns since the epoch), nulls kept."""
    import pyarrow as pa

    if pa.types.is_timestamp(column.type) or pa.types.is_duration(column.type):
        column = column.cast(pa.int64())
    return [None if v is None else int(v) for v in column.to_pylist()]


def _as_int64(column: Any) -> list[int]:
    return [v for v in _int64_values(column) if v is not None]


def read_rrd(path: str | Path) -> RrdSummary:
    """Summarise the first recording store of an .rrd file."""
    import rerun as rr

    try:
        reader = rr.chunk.RrdReader(str(path))
        recordings = reader.recordings()
        if not recordings:
            raise VizError("the .rrd file holds no recording", path=path)
        store = reader.stream(store=recordings[0]).collect()
        blueprints = len(reader.blueprints())
    except VizError:
        raise
    except Exception as err:  # rerun raises plain ValueError/OSError on unreadable files
        raise VizError(f"cannot read the .rrd file: {err}", path=path) from err
    entry = recordings[0]
    entities: dict[str, EntitySummary] = {}
    ranges: dict[str, tuple[int, int]] = {}
    chunks = list(store.stream())
    for chunk in chunks:
        name = _norm(chunk.entity_path)
        summary = entities.setdefault(name, EntitySummary(name))
        batch = chunk.to_record_batch()
        timelines = set(chunk.timeline_names)
        summary.timelines |= timelines
        summary.components |= {
            n for n in batch.schema.names if n not in timelines and not n.startswith("rerun.")
        }
        if chunk.is_static:
            summary.static_rows += chunk.num_rows
        else:
            summary.temporal_rows += chunk.num_rows
        for timeline in timelines:
            values = _as_int64(batch.column(timeline))
            if values:
                lo, hi = min(values), max(values)
                old = ranges.get(timeline)
                ranges[timeline] = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
    return RrdSummary(
        application_id=str(entry.application_id),
        recording_id=str(entry.recording_id),
        entities=entities,
        timeline_ranges=ranges,
        num_blueprints=blueprints,
        _chunks=chunks,
    )
