"""Edge-aware, reach-capped hole filling (``rigkit.densify``), on scenes with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from rigkit import synthetic as syn
from rigkit.densify import fill_holes
from rigkit.errors import InputError
from rigkit.fit import FITTERS
from rigkit.fit.base import Support


def _textured(h, w, seed=0):
    return syn.noise_texture(h, w, seed)


def test_hole_in_a_slanted_plane_is_filled_to_within_one_percent():
    h, w = 120, 160
    yy, xx = np.mgrid[:h, :w]
    inv = 0.5 + 0.002 * xx + 0.001 * yy  # 1/z affine in the image: a plane
    depth = (1.0 / inv).astype(np.float32)
    holey = depth.copy()
    holey[50:62, 70:85] = np.nan
    out, sup = fill_holes(holey, _textured(h, w), reach=16)
    hole = np.isnan(holey)
    assert np.all(np.isfinite(out[hole]))
    # exact for 1/z of a plane under uniform weights; the texture's edges cost a little
    assert np.max(np.abs(out[hole] - depth[hole]) / depth[hole]) < 0.01
    assert np.all(sup[hole] == Support.FILLED)
    assert np.array_equal(out[~hole], holey[~hole])  # known pixels never change
    assert np.all(sup[~hole] == Support.OBSERVED)


def test_reach_caps_how_far_filling_goes():
    depth = np.full((80, 80), 2.0, np.float32)
    depth[:, 40:] = np.nan
    out, sup = fill_holes(depth, np.full((80, 80, 3), 128, np.uint8), reach=5)
    assert np.all(np.isfinite(out[:, 40:45]))
    assert np.all(np.isnan(out[:, 47:]))
    np.testing.assert_allclose(out[:, 40:45], 2.0, rtol=1e-3)
    assert np.all(sup[:, 47:] == Support.UNKNOWN)


def test_colour_edges_keep_near_and_far_apart():
    h, w = 60, 120
    guide = np.zeros((h, w, 3), np.uint8)
    guide[:, :60] = (0, 0, 220)  # red object, near
    guide[:, 60:] = (220, 120, 0)  # blue wall, far
    depth = np.where(np.arange(w)[None, :] < 60, 1.0, 3.0).astype(np.float32).repeat(h, 0)
    holey = depth.copy()
    holey[20:40, 50:70] = np.nan  # a hole across the boundary
    out, _ = fill_holes(holey, guide, reach=20, sigma_color=4.0)
    hole = np.isnan(holey)
    err = np.abs(out - depth) / depth
    assert np.median(err[hole]) < 0.01
    assert np.mean(err[hole] > 0.1) < 0.05  # blends of near and far stay rare


def test_only_the_asked_support_codes_are_filled():
    depth = np.full((40, 40), 1.5, np.float32)
    depth[:, 30:] = np.nan
    support = np.full((40, 40), Support.OBSERVED, np.uint8)
    support[:, 30:35] = Support.OCCLUDED
    support[:, 35:] = Support.OUTSIDE
    out, sup = fill_holes(depth, np.full((40, 40, 3), 90, np.uint8), support, reach=10)
    assert np.all(sup[:, 30:35] == Support.FILLED)
    assert np.all(np.isnan(out[:, 35:])) and np.all(sup[:, 35:] == Support.OUTSIDE)


def test_large_images_are_filled_at_a_working_resolution_without_touching_known_pixels():
    h, w = 300, 400
    depth = np.full((h, w), 2.5, np.float32)
    depth[100:140, 150:220] = np.nan
    out, _ = fill_holes(depth, _textured(h, w), reach=40, work_pixels=20_000)
    np.testing.assert_allclose(out[100:140, 150:220], 2.5, rtol=1e-3)
    assert np.array_equal(out[:100], depth[:100])


def test_inputs_are_checked():
    d = np.ones((10, 10), np.float32)
    with pytest.raises(InputError, match="guide"):
        fill_holes(d, np.zeros((9, 10, 3), np.uint8))
    with pytest.raises(InputError, match="depth"):
        fill_holes(d.astype(np.float64), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="reach"):
        fill_holes(d, np.zeros((10, 10, 3), np.uint8), reach=0)


def test_reproject_fill_option_fills_occlusions_and_holes():
    rig = syn.example_rig(mono_size=(240, 180), rs_size=(160, 120), baseline=0.06, angle_deg=2.0)
    scene = syn.default_scene()
    _, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    rs_depth = syn.degrade_depth(rs_depth, seed=2, sigma_at_1m=0.0, quantum=0.0, edge_px=0)
    mono, gt = syn.render(scene, rig["mono"])
    plain = FITTERS["reproject"]().fit(mono, None, rs_depth, rig)
    filled = FITTERS["reproject"](fill=True).fit(mono, None, rs_depth, rig)
    got = filled.support == Support.FILLED
    assert got.sum() > 100
    assert np.all(np.isnan(plain.depth[got]))
    assert np.isnan(filled.depth).sum() < np.isnan(plain.depth).sum()
    rel = np.abs(filled.depth[got] - gt[got]) / gt[got]
    assert np.median(rel[np.isfinite(rel)]) < 0.05
    assert filled.info["counts"]["filled"] == got.sum()
