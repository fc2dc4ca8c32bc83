"""Bundle adjustment with fixed intrinsics (pycolmap/Ceres), shared by map and refine."""

from __future__ import annotations

from typing import Any


def solve_bundle(rec: Any, config: Any, *, refine_poses: bool) -> None:
    """Run a robust (Cauchy) bundle adjustment of ``rec`` over ``config``'s images and points.

    Intrinsics are always held constant (they come from calibration); poses move only when
    ``refine_poses`` and ``config`` leaves them variable."""
    import pycolmap

    for camera_id in rec.cameras:
        config.set_constant_cam_intrinsics(camera_id)
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = False
    options.refine_principal_point = False
    options.refine_extra_params = False
    options.refine_rig_from_world = refine_poses
    options.print_summary = False
    options.ceres.loss_function_type = pycolmap.LossFunctionType.CAUCHY
    pycolmap.create_default_bundle_adjuster(options, config, rec).solve()


def bundle_adjust_points(rec: Any) -> None:
    """Refine the 3-D points only: poses and intrinsics held constant."""
    import pycolmap

    config = pycolmap.BundleAdjustmentConfig()
    for image_id in rec.reg_image_ids():
        config.add_image(image_id)
        config.set_constant_rig_from_world_pose(rec.image(image_id).frame_id)
    solve_bundle(rec, config, refine_poses=False)


def drop_bad_points(rec: Any, max_error_px: float) -> None:
    """Delete the points whose mean reprojection error exceeds ``max_error_px``."""
    rec.update_point_3d_errors()
    for pid in list(rec.point3D_ids()):
        if rec.point3D(pid).error > max_error_px:
            rec.delete_point3D(pid)
