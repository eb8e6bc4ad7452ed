"""Hole filling with a background prior (``rigkit.densify``), on scenes with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from rigkit import synthetic as syn
from rigkit.densify import fill_holes, fill_nearest
from rigkit.errors import InputError
from rigkit.fit import FITTERS
from rigkit.fit.base import Support


def _textured(h, w, seed=0):
    return syn.noise_texture(h, w, seed)


def test_hole_in_a_slanted_plane_is_filled_to_within_two_percent():
    h, w = 120, 160
    yy, xx = np.mgrid[:h, :w]
    # 1/z affine in the image: a plane, steep enough that depth changes by 14 % across the
    # far-side window, so the prior drops part of the near side of the slope (its known bias)
    inv = 0.5 + 0.002 * xx + 0.001 * yy
    depth = (1.0 / inv).astype(np.float32)
    holey = depth.copy()
    holey[50:62, 70:85] = np.nan
    out, sup = fill_holes(holey, _textured(h, w), reach=16)
    hole = np.isnan(holey)
    err = np.abs(out[hole] - depth[hole]) / depth[hole]
    assert np.all(np.isfinite(err))
    assert err.max() < 0.02 and np.median(err) < 0.01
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


def test_holes_beyond_the_filter_radius_are_filled_from_coarser_levels():
    depth = np.full((200, 200), 1.8, np.float32)
    depth[60:140, 60:140] = np.nan  # 40 px from the nearest known pixel, the radius is 8
    out, sup = fill_holes(depth, _textured(200, 200), reach=60, radius=8)
    np.testing.assert_allclose(out[60:140, 60:140], 1.8, rtol=1e-4)
    assert np.all(sup[60:140, 60:140] == Support.FILLED)


def test_colour_edges_keep_surfaces_of_similar_depth_apart():
    # two surfaces 7 % apart (within ``jump``, so the background prior keeps both): the guide
    # alone must keep each side's depth on its side of the colour edge
    h, w = 60, 120
    guide = np.zeros((h, w, 3), np.uint8)
    guide[:, :60] = (0, 0, 220)
    guide[:, 60:] = (220, 120, 0)
    depth = np.where(np.arange(w)[None, :] < 60, 2.0, 2.14).astype(np.float32).repeat(h, 0)
    holey = depth.copy()
    holey[20:40, 50:70] = np.nan  # a hole across the boundary
    out, _ = fill_holes(holey, guide, reach=20)
    hole = np.isnan(holey)
    err = np.abs(out - depth) / depth
    assert np.median(err[hole]) < 0.01
    assert np.mean(err[hole] > 0.02) < 0.1  # blends of the two sides stay rare


def _box_before_wall(size=(240, 180), edge_px=0, baseline=0.08, reach=40):
    """A near box (1.2 m) in front of a far wall (3 m), seen by the example rig; returns the
    reprojected fit without fill, the filled (depth, support), the mono ground truth and the
    mono image."""
    rig = syn.example_rig(mono_size=size, rs_size=(160, 120), baseline=baseline, angle_deg=0.0)
    scene = [syn.plane([0, 0, 3.0], np.eye(3), 8.0, 6.0, seed=1)]
    scene += syn.box([0.0, 0.0, 1.2], [0.3, 0.3, 0.3], seed=2)
    _, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    if edge_px:  # the RealSense's own hole on the far side of the edge
        rs_depth = syn.degrade_depth(
            rs_depth, sigma_at_1m=0, quantum=0, edge_px=edge_px, blob_fraction=0
        )
    mono, gt = syn.render(scene, rig["mono"])
    plain = FITTERS["reproject"]().fit(mono, None, rs_depth, rig)
    filled = fill_holes(plain.depth, mono, plain.support, reach=reach)
    return plain, filled, gt, mono


@pytest.mark.parametrize("edge_px", [0, 3])
def test_the_occlusion_shadow_takes_the_far_wall_never_the_box(edge_px):
    plain, (depth, support), gt, _ = _box_before_wall(edge_px=edge_px)
    shadow = plain.support == Support.OCCLUDED
    assert shadow.sum() > 200  # the box casts a shadow the mono camera sees
    assert np.all(gt[shadow] > 2.9)  # which is the wall
    assert np.all(support[shadow] == Support.FILLED)
    rel = np.abs(depth - gt) / gt
    assert rel[shadow].max() < 0.01  # far depth, no blend with the box at 1.2 m
    got = (support == Support.FILLED) & np.isfinite(gt)
    assert got.sum() >= shadow.sum()
    assert np.mean(rel[got] > 0.05) < 0.002  # nowhere a smear across the edge


def test_a_shadow_wider_than_the_filter_reach_still_takes_the_wall():
    # 30 cm baseline: the shadow is about 50 px wide; its pixels near the box are within
    # ``reach`` of known depth (the box) but farther from the wall than the coarse level reaches
    # (2 r 2 = 32 px): they must take the row background (the wall), never the nearest pixel
    plain, (depth, support), gt, _ = _box_before_wall((480, 360), baseline=0.3, reach=24)
    occluded = plain.support == Support.OCCLUDED
    shadow = occluded & (gt > 2.9)  # (reproject marks one column of the box's outline too)
    assert shadow.sum() > 0.95 * occluded.sum()
    assert (shadow.sum(axis=1) >= 45).any()
    got = shadow & (support == Support.FILLED)
    assert got.sum() > 0.9 * shadow.sum()
    assert np.max(np.abs(depth[got] - gt[got]) / gt[got]) < 0.01


def test_the_plain_guided_filter_smears_into_the_same_shadow():
    # the reference the prior is there for: without it the box bleeds into its shadow
    import cv2

    plain, _, gt, mono = _box_before_wall()
    shadow = plain.support == Support.OCCLUDED
    grey = cv2.cvtColor(mono, cv2.COLOR_BGR2GRAY)
    known = np.isfinite(plain.depth)
    z = np.where(known, plain.depth, 0).astype(np.float32)
    num = cv2.ximgproc.guidedFilter(grey, z, 8, 1e-3 * 255**2)
    den = cv2.ximgproc.guidedFilter(grey, known.astype(np.float32), 8, 1e-3 * 255**2)
    est = num[shadow] / den[shadow]
    assert np.mean(np.abs(est - gt[shadow]) / gt[shadow] > 0.05) > 0.3


def test_only_the_asked_support_codes_are_filled():
    depth = np.full((40, 40), 1.5, np.float32)
    depth[:, 30:] = np.nan
    support = np.full((40, 40), Support.OBSERVED, np.uint8)
    support[:, 30:35] = Support.OCCLUDED
    support[:, 35:] = Support.OUTSIDE
    out, sup = fill_holes(depth, np.full((40, 40, 3), 90, np.uint8), support, reach=10)
    assert np.all(sup[:, 30:35] == Support.FILLED)
    assert np.all(np.isnan(out[:, 35:])) and np.all(sup[:, 35:] == Support.OUTSIDE)


def test_fill_nearest_completes_what_the_reach_left_with_the_nearest_depth():
    # two walls, 1.5 m left and 3 m right, and a wide gap between them beyond the reach
    depth = np.full((40, 120), np.nan, np.float32)
    depth[:, :30], depth[:, 90:] = 1.5, 3.0
    support = np.where(np.isfinite(depth), Support.OBSERVED, Support.UNKNOWN).astype(np.uint8)
    support[:5] = np.where(np.isfinite(depth[:5]), Support.OBSERVED, Support.OUTSIDE)
    part, psup = fill_holes(depth, np.full((40, 120, 3), 90, np.uint8), support, reach=6)
    assert np.isnan(part[20, 45:75]).all()  # beyond the reach
    out, sup = fill_nearest(part, psup)
    assert np.array_equal(out[np.isfinite(part)], part[np.isfinite(part)])  # kept as they are
    gap = np.isnan(part) & (psup == Support.UNKNOWN)
    assert np.all(sup[gap] == Support.FILLED) and np.all(np.isfinite(out[gap]))
    np.testing.assert_allclose(out[20, 40:58], 1.5, rtol=1e-6)  # the nearer wall of each side
    np.testing.assert_allclose(out[20, 63:80], 3.0, rtol=1e-6)
    # only the codes asked for: OUTSIDE is not among the defaults, and the inputs stay as they were
    assert np.isnan(out[:5, 45:75]).all() and np.all(sup[:5, 45:75] == Support.OUTSIDE)
    assert np.isnan(part[20, 45:75]).all() and psup[20, 60] == Support.UNKNOWN
    every = fill_nearest(part, psup, (Support.UNKNOWN, Support.OUTSIDE))[0]
    assert np.isfinite(every).all()
    with pytest.raises(InputError, match="support"):
        fill_nearest(part, psup[:10])


def test_a_grey_guide_gives_the_same_result_as_its_bgr_copy():
    depth = np.full((50, 60), 2.0, np.float32)
    depth[:, 20:] += 0.5
    depth[10:30, 15:25] = np.nan
    grey = _textured(50, 60)[:, :, 1].copy()
    a = fill_holes(depth, grey)
    b = fill_holes(depth, np.repeat(grey[:, :, None], 3, axis=2))
    assert np.array_equal(a[0], b[0], equal_nan=True) and np.array_equal(a[1], b[1])


def test_inputs_are_checked():
    d = np.ones((10, 10), np.float32)
    g = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(InputError, match="guide"):
        fill_holes(d, np.zeros((9, 10, 3), np.uint8))
    with pytest.raises(InputError, match="guide"):
        fill_holes(d, np.zeros((10, 10), np.float32))
    with pytest.raises(InputError, match="depth"):
        fill_holes(d.astype(np.float64), g)
    with pytest.raises(InputError, match="reach"):
        fill_holes(d, g, reach=0)
    with pytest.raises(InputError, match="radius"):
        fill_holes(d, g, radius=0)
    with pytest.raises(InputError, match="jump"):
        fill_holes(d, g, jump=1.5)
    with pytest.raises(InputError, match="sigma_color"):
        fill_holes(d, g, sigma_color=0)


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
    assert np.median(rel[np.isfinite(rel)]) < 0.02
    assert np.mean(rel[np.isfinite(rel)] <= 0.05) > 0.6
    assert filled.info["counts"]["filled"] == got.sum()
