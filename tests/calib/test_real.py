"""Calibration on real recordings from ../shared/data/calib (skipped off-CI when absent).

OpenCV's chessboard stereo set (its own left fx is 535.9), OpenCV's ChArUco photo, and
caliscope's four-camera ChArUco videos (their camera_array.toml is an estimate, not the truth).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rigkit.calib import BoardDetector, calibrate_sources, load_board
from rigkit.calib.caliscope import read_caliscope_array
from rigkit.calib.extrinsics import rotation_angle_deg
from rigkit.calib.multiview import multiview_score
from rigkit.calib.pipeline import paired_detections
from rigkit.io import read_image

BOARDS = Path(__file__).resolve().parents[2] / "calib" / "boards"


def test_opencv_chessboard_stereo_set_meets_its_reference(data_root):
    d = data_root / "calib" / "opencv_chessboard_stereo"
    cal = calibrate_sources(
        load_board(BOARDS / "opencv_chessboard_9x6.yaml"),
        {"left": str(d / "left*.jpg"), "right": str(d / "right*.jpg")},
    )
    assert len(cal.views["left"].detections) == 13
    assert len(cal.views["right"].detections) == 13
    paired = set(cal.pairing["left"].values()) & set(cal.pairing["right"].values())
    assert len(paired) == 13
    pair = cal.pairs[0]
    assert len(pair.views) >= 12 and pair.rms <= 0.5
    assert abs(cal.rig["left"].fx / 535.9 - 1) < 0.01
    # the view OpenCV's own file shows as the outlier (1.18 px against ~0.2) is rejected
    assert "left02" in cal.intrinsics["left"].rejected
    assert 0.075 < pair.baseline < 0.09  # ~3.3 squares of 25 mm


def test_charuco_photo_shows_at_least_20_corners(data_root):
    img = read_image(data_root / "calib" / "charuco_photo" / "choriginal.jpg")
    det = BoardDetector(load_board(BOARDS / "charuco_photo_5x7.yaml")).detect(img)
    assert det is not None and len(det) >= 20


def test_caliscope_four_cameras_from_video_agree_with_their_estimate(data_root):
    root = data_root / "calib" / "caliscope_4cam"
    ext = root / "calibration" / "extrinsic"
    theirs = read_caliscope_array(root / "camera_array.toml")
    cal = calibrate_sources(
        load_board(BOARDS / "caliscope_4x5_inverted.yaml"),
        {f"cam{i}": str(ext / f"cam_{i}.mp4") for i in range(4)},
        timestamps=str(ext / "timestamps.csv"),
        every=2,  # half the frames keeps the test short; the benchmark uses them all
        cross_validation=False,
    )
    assert set(cal.rig.cameras) == {"cam0", "cam1", "cam2", "cam3"}
    own_cams, own_poses = cal.candidates["per-camera"]
    for n in cal.rig.cameras:
        # the videos show the board over a small part of each image, so K is loose: a few %
        assert abs(own_cams[n].fx / theirs[n].fx - 1) < 0.05, n
        if n == "cam0":
            continue
        Ra, ta = own_poses[n]
        Rb, tb = theirs.poses[n]
        assert rotation_angle_deg(Ra @ Rb.T) < 6.0, n
        assert abs(np.linalg.norm(ta) / np.linalg.norm(tb) - 1) < 0.1, n
    # judged by the multi-view RMS on the same detections, the chosen calibration, on moments
    # it did not see, does at least as well as caliscope's own on the moments it fitted
    dets = paired_detections(cal.views, cal.pairing)
    their_rms = multiview_score(theirs.cameras, theirs.poses, dets).rms
    mv = cal.multiview
    assert mv["in_sample"]["moments"] >= 20
    assert mv["held_out"]["rms_px"] <= their_rms
    assert mv["in_sample"]["rms_px"] < their_rms
    assert mv["held_out"]["rms_px"] <= mv["candidates"]["per-camera"]["held_out_rms_px"]
