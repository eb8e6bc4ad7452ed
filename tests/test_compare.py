"""rigkit.compare: the Middlebury-as-a-rig frames are geometrically exact."""

import numpy as np

from rigkit.compare import realsense_view
from rigkit.datasets import load_scene
from rigkit.viz import error_map, figure_grid


def test_realsense_view_depth_lands_on_the_mono_ground_truth(data_root):
    frame = realsense_view(load_scene("motorcycle", data_root), scale=0.5)
    assert frame.rs_color.shape[:2] == frame.rs_depth.shape == (248, 370)
    assert frame.rig["realsense"].size == (370, 248)
    v, u = np.nonzero(np.isfinite(frame.rs_depth))
    z = frame.rs_depth[v, u]
    X = frame.rig["realsense"].backproject(np.column_stack([u, v]), z)
    T = frame.rig.transform("realsense", "mono")
    Xm = X @ T[:3, :3].T + T[:3, 3]
    px = np.round(frame.rig["mono"].project(Xm)).astype(int)
    h, w = frame.gt.shape
    ok = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
    px, zm = px[ok], Xm[ok, 2]
    visible = frame.mask[px[:, 1], px[:, 0]]
    rel = np.abs(zm[visible] - frame.gt[px[visible, 1], px[visible, 0]]) / zm[visible]
    # most transferred points agree with the left ground truth (the rest fall on occluders)
    assert np.median(rel) < 0.005 and np.mean(rel < 0.02) > 0.9


def test_degraded_view_has_holes_and_noise(data_root):
    scene = load_scene("cones", data_root)
    clean, noisy = realsense_view(scene), realsense_view(scene, degrade=True, seed=1)
    assert np.isnan(noisy.rs_depth).mean() > np.isnan(clean.rs_depth).mean() + 0.01
    both = np.isfinite(clean.rs_depth) & np.isfinite(noisy.rs_depth)
    assert 0 < np.abs(clean.rs_depth[both] - noisy.rs_depth[both]).mean() < 0.1


def test_error_map_and_grid_shapes():
    gt = np.full((10, 20), 2.0, np.float32)
    pred = gt * 1.05
    pred[0, 0] = np.nan
    e = error_map(pred, gt)
    assert e.shape == (10, 20, 3) and tuple(e[0, 0]) == (160, 60, 0)
    g = figure_grid([[("a", e), ("b", e)], [("c", e)]], tile_height=40)
    assert g.shape[0] == 2 * (40 + 28) and g.shape[1] == 2 * 80
