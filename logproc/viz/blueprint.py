"""The default Rerun blueprint, as data: a tree of containers and views.

:func:`default_layout` says what the viewer shows (3-D map and trajectory, the camera image
with keypoints, the enhanced image beside it when the enhancer runs, IMU plots, per-frame
stats, the status log); :func:`to_rerun` turns that tree into ``rerun.blueprint`` objects.
The tree is plain data so it can be checked without a viewer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from logproc.viz import entities as ent

if TYPE_CHECKING:
    import rerun.blueprint as rrb

ViewKind = Literal["spatial3d", "spatial2d", "timeseries", "textlog"]
ContainerKind = Literal["horizontal", "vertical", "tabs"]


@dataclass(frozen=True)
class ViewSpec:
    """One view: its kind, the entity subtree it shows (``origin``) and its title."""

    kind: ViewKind
    origin: str
    name: str


@dataclass(frozen=True)
class ContainerSpec:
    """A container of views or containers; ``shares`` are the relative sizes of the children."""

    kind: ContainerKind
    children: tuple[ContainerSpec | ViewSpec, ...]
    shares: tuple[float, ...] | None = None


def default_layout(*, show_enhanced: bool = False, show_imu: bool = True) -> ContainerSpec:
    """The layout logproc sends with every recording.

    Left: the 3-D view (map points, map path, trajectory by status, ground truth, the mission
    camera with its image) over the per-frame stats. Right: the camera image with keypoints
    and inliers (beside the enhanced image when ``show_enhanced``), the IMU plots and, in tabs,
    the failed stretches and the status log.
    """
    images: ContainerSpec | ViewSpec = ViewSpec("spatial2d", ent.IMAGE, "camera (raw)")
    if show_enhanced:
        images = ContainerSpec(
            "horizontal", (images, ViewSpec("spatial2d", ent.ENHANCED, "camera (enhanced)"))
        )
    right: list[ContainerSpec | ViewSpec] = [images]
    shares = [3.0]
    if show_imu:
        right += [
            ViewSpec("timeseries", ent.IMU_ACCEL, "IMU accelerometer (m/s²)"),
            ViewSpec("timeseries", ent.IMU_GYRO, "IMU gyroscope (rad/s)"),
        ]
        shares += [1.0, 1.0]
    right.append(
        ContainerSpec(
            "tabs",
            (
                ViewSpec("textlog", ent.EVENTS, "failed stretches"),
                ViewSpec("textlog", ent.STATUS_LOG, "status"),
            ),
        )
    )
    shares.append(1.0)
    left = ContainerSpec(
        "vertical",
        (
            ViewSpec("spatial3d", ent.WORLD, "map and trajectory"),
            ContainerSpec(
                "tabs",
                (
                    ViewSpec("timeseries", ent.STATS_INLIERS, "inliers per frame"),
                    ViewSpec("timeseries", ent.STATS_MATCHES, "matches per frame"),
                    ViewSpec("timeseries", ent.STATS_STATUS, "status per frame"),
                ),
            ),
        ),
        shares=(3.0, 1.0),
    )
    return ContainerSpec(
        "horizontal",
        (left, ContainerSpec("vertical", tuple(right), shares=tuple(shares))),
        shares=(3.0, 2.0),
    )


def views(layout: ContainerSpec | ViewSpec) -> list[ViewSpec]:
    """Every view of a layout, depth first."""
    if isinstance(layout, ViewSpec):
        return [layout]
    return [v for child in layout.children for v in views(child)]


def to_rerun(layout: ContainerSpec) -> rrb.Blueprint:
    """The layout as a ``rerun.blueprint.Blueprint``."""
    import rerun.blueprint as rrb

    def convert(node: ContainerSpec | ViewSpec) -> rrb.Container | rrb.View:
        if isinstance(node, ViewSpec):
            if node.kind == "spatial3d":
                return rrb.Spatial3DView(origin=node.origin, name=node.name)
            if node.kind == "spatial2d":
                return rrb.Spatial2DView(origin=node.origin, name=node.name)
            if node.kind == "timeseries":
                return rrb.TimeSeriesView(origin=node.origin, name=node.name)
            return rrb.TextLogView(origin=node.origin, name=node.name)
        children = [convert(c) for c in node.children]
        shares = list(node.shares) if node.shares is not None else None
        if node.kind == "horizontal":
            return rrb.Horizontal(*children, column_shares=shares)
        if node.kind == "vertical":
            return rrb.Vertical(*children, row_shares=shares)
        return rrb.Tabs(*children)

    return rrb.Blueprint(convert(layout))
