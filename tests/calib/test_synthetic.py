"""Calibration of a known two-camera rig from rendered ChArUco views (exact ground truth).

The rig: a 1920x1440 mono camera with k1 = -0.2 and a 640x480 camera 5 cm to its right, turned
2 degrees; 24 board poses; anti-aliased renders (supersample 2) with lens blur and noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from rigkit.calib import BoardDetector, CameraViews, board_from_dict, calibrate_views
from rigkit.calib.extrinsics import rotation_angle_deg
from rigkit.calib.views import random_board_poses, render_quad, render_rig_views, subpixel_rays
from rigkit.camera import Camera
from rigkit.synthetic import example_rig, render

BOARD = board_from_dict(
    {
        "type": "charuco",
        "squares": [8, 6],
        "square": 0.035,
        "marker": 0.026,
        "dictionary": "DICT_5X5_100",
    }
)


@pytest.fixture(scope="module")
def scene():
    rig = example_rig(mono_size=(1920, 1440), mono_dist=[-0.2, 0.04, 0, 0, 0])
    poses = random_board_poses(BOARD, rig["mono"], 24, seed=1)
    images = render_rig_views(BOARD, rig, poses, supersample=2, blur_sigma=0.8, noise_sigma=2.0)
    det = BoardDetector(BOARD)
    views = {}
    for name, imgs in images.items():
        found = {str(i): det.detect(img) for i, img in enumerate(imgs)}
        views[name] = CameraViews(
            name,
            rig[name].size,
            {k: d for k, d in found.items() if d is not None},
            len(imgs),
            [k for k, d in found.items() if d is None],
        )
    pairing = {n: {k: k for k in v.detections} for n, v in views.items()}
    return rig, poses, views, pairing


def test_fast_board_renderer_matches_synthetic_render():
    cam = Camera(320, 240, [[230, 0, 160], [0, 230, 120], [0, 0, 1]], [-0.2, 0.04, 0, 0, 0])
    from rigkit.calib.views import board_quad

    quad = board_quad(BOARD)
    R, t = random_board_poses(BOARD, cam, 1, seed=3)[0]
    fast = render_quad(quad, cam, subpixel_rays(cam, 2), R, t)
    ref, _ = render([quad], cam, R, t, supersample=2)
    assert np.abs(fast.astype(int) - ref).mean() < 0.1


def test_rendered_corners_sit_where_the_true_camera_projects_them(scene):
    rig, poses, views, _ = scene
    P = BOARD.corner_points()
    errs = []
    for k, d in views["mono"].detections.items():
        R, t = poses[int(k)]
        errs.append(rig["mono"].project(P[d.ids] @ R.T + t) - d.corners)
    e = np.concatenate(errs)
    assert np.abs(e.mean(axis=0)).max() < 0.02  # no bias
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.15


def test_synthetic_rig_recovers_intrinsics_baseline_and_rotation(scene):
    rig, _, views, pairing = scene
    cal = calibrate_views(BOARD, views, pairing, reference="mono")
    for name in ("mono", "realsense"):
        true, got = rig[name], cal.rig[name]
        assert abs(got.fx / true.fx - 1) < 0.003, name
        assert abs(got.fy / true.fy - 1) < 0.003, name
        assert abs(got.cx - true.cx) < 2.0, name
        assert abs(got.cy - true.cy) < 2.0, name
    assert abs(cal.rig["mono"].dist[0] - (-0.2)) < 0.01
    R0, t0 = rig.poses["realsense"]
    R1, t1 = cal.rig.poses["realsense"]
    assert abs(np.linalg.norm(t1) / np.linalg.norm(t0) - 1) < 0.01
    assert rotation_angle_deg(R1 @ R0.T) < 0.2
    assert np.allclose(t1, t0, atol=0.001)  # the convention X_rs = R X_mono + t, not its inverse
    # clean synthetic data: the two halves agree closely over the whole image
    assert cal.cross["mono"]["max_px"] < 2.0
    assert cal.intrinsics["mono"].rms < 0.3


def test_fixed_intrinsics_are_kept_and_the_pose_still_found(scene):
    rig, _, views, pairing = scene
    cal = calibrate_views(
        BOARD, views, pairing, reference="mono", fixed={"realsense": rig["realsense"]}
    )
    assert cal.rig["realsense"] == rig["realsense"]
    assert cal.intrinsics["realsense"].fixed
    assert not cal.pairs[0].joint
    assert abs(cal.rig.baseline("mono", "realsense") / 0.05 - 1) < 0.01


def test_three_camera_rig_poses_are_chained_then_refined_together():
    from rigkit.rig import Rig

    base = example_rig(mono_size=(640, 480), rs_size=(640, 480), mono_dist=[-0.1, 0.01, 0, 0, 0])
    c = base["realsense"]
    R3 = cv2_rot([0.0, -0.06, 0.02])
    rig = Rig(
        {"a": base["mono"], "b": c, "c": c},
        {"b": base.poses["realsense"], "c": (R3, -R3 @ np.array([-0.08, 0.01, 0.0]))},
        "a",
    )
    poses = random_board_poses(BOARD, rig["a"], 16, seed=4, distance=(0.5, 0.8), max_tilt_deg=30)
    images = render_rig_views(BOARD, rig, poses)
    det = BoardDetector(BOARD)
    views = {}
    for name, imgs in images.items():
        found = {str(i): det.detect(img) for i, img in enumerate(imgs)}
        views[name] = CameraViews(
            name, rig[name].size, {k: d for k, d in found.items() if d is not None}, len(imgs)
        )
    pairing = {n: {k: k for k in v.detections} for n, v in views.items()}
    cal = calibrate_views(BOARD, views, pairing, reference="a")
    assert cal.bundle is not None and cal.bundle.rms_after <= cal.bundle.rms_before
    for n in ("b", "c"):
        R0, t0 = rig.poses[n]
        R1, t1 = cal.rig.poses[n]
        assert rotation_angle_deg(R1 @ R0.T) < 0.2, n
        assert np.linalg.norm(t1 - t0) < 0.002, n


def cv2_rot(rvec) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
