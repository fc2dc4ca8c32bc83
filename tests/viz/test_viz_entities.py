"""Entity conventions: pixel shift, up-axis guess, trajectory runs, failed-frame markers."""

from __future__ import annotations

import numpy as np

from logproc.geometry import Pose, exp_so3
from logproc.viz import entities as ent


def test_rerun_pixels_are_opencv_plus_half() -> None:
    out = ent.rerun_from_opencv_pixels(np.array([[0.0, 0.0], [10.0, 20.0]]))
    np.testing.assert_allclose(out, [[0.5, 0.5], [10.5, 20.5]])
    assert out.dtype == np.float32
    assert ent.rerun_from_opencv_pixels(np.zeros((0, 2))).shape == (0, 2)


def _cams(base: np.ndarray, headings: np.ndarray, up: np.ndarray) -> list[Pose]:
    """Cameras with orientation ``base`` (world_from_cam) turned about the world ``up``."""
    return [Pose(exp_so3(up * h) @ base, np.zeros(3)) for h in headings]


def test_up_axis_for_forward_down_and_tilted_cameras() -> None:
    headings = np.linspace(0.0, 2.5, 9)
    z_up = np.array([0.0, 0.0, 1.0])
    # Upright, looking along +x in a z-up world: cam x -> -y, cam y -> -z, cam z -> +x.
    forward = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    assert ent.up_axis_from_cameras(_cams(forward, headings, z_up)) == "+z"
    # Looking straight down (survey): cam z -> -z.
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    assert ent.up_axis_from_cameras(_cams(down, headings, z_up)) == "+z"
    # Tilted 45° down.
    tilted = forward @ exp_so3(np.array([-np.pi / 4, 0.0, 0.0]))
    assert ent.up_axis_from_cameras(_cams(tilted, headings, z_up)) == "+z"
    # A y-up world (the SUBVO pool SfM frame): cameras looking down -y.
    y_up = np.array([0.0, 1.0, 0.0])
    down_y = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    assert ent.up_axis_from_cameras(_cams(down_y, headings, y_up)) == "+y"
    # One heading only: x does not fix up; the cameras are taken as upright.
    assert ent.up_axis_from_cameras(_cams(forward, np.zeros(3), z_up)) == "+z"
    assert ent.up_axis_from_cameras(_cams(tilted, np.zeros(3), z_up)) == "+z"
    assert ent.up_axis_from_cameras([]) is None


def test_runs_of_localized() -> None:
    assert ent.runs_of_localized([False, True, True, False, True]) == [(1, 3), (4, 5)]
    assert ent.runs_of_localized([True, True]) == [(0, 2)]
    assert ent.runs_of_localized([False]) == []
    assert ent.runs_of_localized([]) == []


def test_failed_markers_interpolate_in_time() -> None:
    t0 = 1_700_000_000_000_000_000
    stamps = [t0, t0 + 10, t0 + 30, t0 + 40, t0 + 50]
    pos = [None, np.array([0.0, 0.0, 0.0]), None, np.array([3.0, 0.0, 0.0]), None]
    markers = ent.failed_marker_positions(stamps, pos)
    # Before the first localized: at it; between: linear in time (20/30); after the last: at it.
    np.testing.assert_allclose(markers, np.array([[0, 0, 0], [2, 0, 0], [3, 0, 0]], dtype=float))
    assert ent.failed_marker_positions(stamps[:1], [None]).shape == (0, 3)
    assert ent.failed_marker_positions(stamps[1:2], pos[1:2]).shape == (0, 3)
