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
