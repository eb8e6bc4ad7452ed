"""The Middlebury loaders' ground truth agrees with the images and with its own geometry."""

import cv2
import numpy as np
import pytest

from rigkit.datasets import DEV_SCENES, load_scene


def photometric_error(dst, src, shift, mask):
    """Mean absolute colour error of ``src`` warped onto ``dst`` by ``x_src = x - shift``."""
    h, w = shift.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx = xs - np.nan_to_num(shift, nan=0.0).astype(np.float32)
    warped = cv2.remap(src, mx, ys, cv2.INTER_LINEAR)
    m = mask & (mx >= 0) & (mx <= w - 1)
    return float(np.abs(warped.astype(np.float32) - dst.astype(np.float32))[m].mean())


@pytest.mark.parametrize("name", DEV_SCENES)
def test_ground_truth_disparity_warps_each_view_onto_the_other(data_root, name):
    s = load_scene(name, data_root)
    for dst, src, disp, nocc, sign in (
        (s.left, s.right, s.disp_left, s.nocc_left, 1.0),  # x_right = x_left - d
        (s.right, s.left, s.disp_right, s.nocc_right, -1.0),  # x_left = x_right + d
    ):
        mask = np.isfinite(disp) if nocc is None else (nocc & np.isfinite(disp))
        gt = photometric_error(dst, src, sign * disp, mask)
        zero = photometric_error(dst, src, np.zeros_like(disp), mask)
        assert gt < 0.35 * zero, f"{name}: gt warp {gt:.1f} vs zero disparity {zero:.1f}"


@pytest.mark.parametrize("name", DEV_SCENES)
def test_depth_and_rig_reproduce_the_disparity(data_root, name):
    s = load_scene(name, data_root)
    h, w = s.disp_left.shape
    v, u = np.nonzero(np.isfinite(s.depth_left))
    idx = np.random.default_rng(0).choice(len(u), 2000, replace=False)
    u, v = u[idx], v[idx]
    X = s.rig["left"].backproject(np.column_stack([u, v]), s.depth_left[v, u])
    T = s.rig.transform("left", "right")
    px = s.rig["right"].project(X @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_allclose(px[:, 0], u - s.disp_left[v, u], atol=1e-3)
    np.testing.assert_allclose(px[:, 1], v, atol=1e-9)
    assert s.depth_left.dtype == np.float32 and s.left.shape[:2] == (h, w)


def test_motorcycle_uses_its_real_calibration(data_root):
    s = load_scene("motorcycle", data_root)
    assert s.doffs == pytest.approx(32.778)
    assert s.rig.baseline("left", "right") == pytest.approx(0.193001)
    assert s.rig["right"].cx - s.rig["left"].cx == pytest.approx(s.doffs)
    d = s.disp_left[300, 400]
    assert s.depth_left[300, 400] == pytest.approx(999.421 * 0.193001 / (d + 32.778), rel=1e-5)
    assert s.nocc_left.dtype == bool and 0.5 < s.nocc_left.mean() < 1.0


def test_bundled_motorcycle_equals_the_shared_copy(data_root):
    from rigkit.datasets import bundled_scene

    a, b = bundled_scene(), load_scene("motorcycle", data_root)
    np.testing.assert_array_equal(a.left, b.left)
    np.testing.assert_array_equal(a.depth_right, b.depth_right)
    assert a.doffs == b.doffs
