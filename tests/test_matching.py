"""rigkit.matching: the feature matcher shared by ``feature`` and the self-calibration."""

from __future__ import annotations

import cv2
import numpy as np

from rigkit.matching import _detector, match_features


def test_sift_keypoints_sit_on_the_feature_not_a_quarter_pixel_off():
    """OpenCV's default SIFT (enable_precise_upscale off) reports every keypoint 0.25 px right
    of and below the feature; the shared matcher's SIFT does not."""
    yy, xx = np.mgrid[0:160, 0:160].astype(np.float64)
    for cx, cy in ((80.0, 64.0), (50.3, 97.7)):
        img = np.uint8(128 + 100 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / 18.0))

        ours = _nearest(_detector("sift", 0)[0], img, cx, cy)
        assert np.all(np.abs(ours - [cx, cy]) < 0.03)
        # the offset the option removes is real: the default detector has it
        default = _nearest(_detector("sift_default", 0)[0], img, cx, cy)
        assert np.all(np.abs(default - [cx, cy] - 0.25) < 0.03)


def _nearest(det, img, cx, cy) -> np.ndarray:
    kps = det.detect(img, None)
    return np.array(min(kps, key=lambda k: np.hypot(k.pt[0] - cx, k.pt[1] - cy)).pt)


def test_matches_of_a_shifted_image_are_shifted_by_exactly_that():
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.integers(0, 255, (240, 320)).astype(np.uint8), (0, 0), 1.5)
    M = np.float32([[1, 0, 3.5], [0, 1, -2.25]])
    moved = cv2.warpAffine(tex, M, (320, 240), flags=cv2.INTER_CUBIC)
    m = match_features(tex, moved, "sift", ransac="homography")
    assert len(m) > 50
    d = m.rs - m.mono
    assert np.all(np.abs(np.median(d, axis=0) - [3.5, -2.25]) < 0.05)


def test_a_hole_beside_a_point_hides_the_edge_unless_holes_count_as_edges():
    from rigkit.matching import sample_depth

    # a near box (1 m) before a wall (3 m), with the RealSense's band of holes between them on
    # the wall's side: the 5 x 5 range test sees only wall and hole around a point on the wall
    d = np.full((40, 40), 3.0, np.float32)
    d[:, :20] = 1.0
    d[:, 20:23] = np.nan
    pts = np.array([[24.0, 20.0], [35.0, 20.0], [10.0, 20.0]])
    plain = sample_depth(d, pts, 0.03)
    assert plain[0] == 3.0 and plain[1] == 3.0 and plain[2] == 1.0
    strict = sample_depth(d, pts, 0.03, hole_is_edge=True)
    assert np.isnan(strict[0]) and strict[1] == 3.0 and strict[2] == 1.0
    # at the image border the outside never counts as a hole
    assert sample_depth(d, np.array([[0.0, 0.0], [39.0, 39.0]]), 0.03, hole_is_edge=True)[1] == 3.0
