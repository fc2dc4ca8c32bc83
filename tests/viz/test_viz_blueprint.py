"""The default blueprint as data, and its conversion to rerun.blueprint."""

from __future__ import annotations

from logproc.viz import entities as ent
from logproc.viz.blueprint import ContainerSpec, default_layout, to_rerun, views


def test_default_layout_shows_3d_image_imu_and_stats() -> None:
    layout = default_layout()
    kinds = {(v.kind, v.origin) for v in views(layout)}
    assert ("spatial3d", ent.WORLD) in kinds
    assert ("spatial2d", ent.IMAGE) in kinds
    assert ("timeseries", ent.IMU_ACCEL) in kinds and ("timeseries", ent.IMU_GYRO) in kinds
    assert ("timeseries", ent.STATS_INLIERS) in kinds
    assert ("textlog", ent.STATUS_LOG) in kinds and ("textlog", ent.EVENTS) in kinds
    assert ("spatial2d", ent.ENHANCED) not in kinds


def test_enhanced_view_sits_beside_the_raw_image() -> None:
    layout = default_layout(show_enhanced=True)
    row = next(
        c
        for c in _containers(layout)
        if c.kind == "horizontal" and {getattr(v, "origin", None) for v in c.children} == {ent.IMAGE, ent.ENHANCED}
    )
    assert len(row.children) == 2
    no_imu = default_layout(show_imu=False)
    assert all(v.origin not in (ent.IMU_ACCEL, ent.IMU_GYRO) for v in views(no_imu))


def test_shares_match_children_and_convert_to_rerun() -> None:
    import rerun.blueprint as rrb

    for show_enhanced in (False, True):
        layout = default_layout(show_enhanced=show_enhanced)
        for c in _containers(layout):
            assert c.shares is None or len(c.shares) == len(c.children)
        assert isinstance(to_rerun(layout), rrb.Blueprint)


def _containers(node: ContainerSpec) -> list[ContainerSpec]:
    out = [node]
    for child in node.children:
        if isinstance(child, ContainerSpec):
            out += _containers(child)
    return out
