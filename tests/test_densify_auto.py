"""``auto``'s hole fill (``rigkit.densify_auto``), on scenes with exact answers."""

from __future__ import annotations

import numpy as np
import pytest

from rigkit import synthetic as syn
from rigkit.densify import fill_holes, fill_nearest
from rigkit.densify_auto import fill_auto
from rigkit.errors import InputError
from rigkit.fit import FITTERS
from rigkit.fit.base import Support

ALL = (Support.UNKNOWN, Support.OCCLUDED, Support.OUTSIDE)


# the global filters average over more of the slope than the guided filter's window: 2.5 %
@pytest.mark.parametrize("median, tol", [(False, 0.02), (True, 0.025)])
def test_a_hole_in_a_slanted_plane_is_filled_to_within_two_percent(median, tol):
    h, w = 120, 160
    yy, xx = np.mgrid[:h, :w]
    depth = (1.0 / (0.5 + 0.002 * xx + 0.001 * yy)).astype(np.float32)  # a plane: 1/z affine
    holey = depth.copy()
    holey[50:62, 70:85] = np.nan
    out, sup = fill_auto(holey, syn.noise_texture(h, w, 0), reach=16, median=median)
    hole = np.isnan(holey)
    err = np.abs(out[hole] - depth[hole]) / depth[hole]
    assert np.all(np.isfinite(err)) and err.max() < tol and np.median(err) < 0.01
    assert np.all(sup[hole] == Support.FILLED) and np.all(sup[~hole] == Support.OBSERVED)
    assert np.array_equal(out[~hole], holey[~hole])  # known pixels never change


def test_without_the_median_or_rows_it_is_fill_holes():
    h, w = 60, 80
    depth = np.full((h, w), 2.0, np.float32)
    depth[:, 40:] = 3.0
    depth[20:40, 30:50] = np.nan
    guide = syn.noise_texture(h, w, 1)
    a, b = fill_auto(depth, guide, reach=12), fill_holes(depth, guide, reach=12)
    assert np.array_equal(a[0], b[0], equal_nan=True) and np.array_equal(a[1], b[1])


def _box_before_wall():
    """A box 1.2 m in front of a wall at 3 m seen by the example rig, the RealSense depth with
    its hole on the far side of each edge: (rig, mono, colour, RealSense depth, mono truth)."""
    rig = syn.example_rig(mono_size=(240, 180), rs_size=(160, 120), baseline=0.08, angle_deg=0.0)
    scene = [syn.plane([0, 0, 3.0], np.eye(3), 8.0, 6.0, seed=1)]
    scene += syn.box([0.0, 0.0, 1.2], [0.3, 0.3, 0.3], seed=2)
    color, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    rs_depth = syn.degrade_depth(rs_depth, sigma_at_1m=0, quantum=0, edge_px=3, blob_fraction=0)
    mono, gt = syn.render(scene, rig["mono"])
    return rig, mono, color, rs_depth, gt


def test_the_median_keeps_the_occlusion_shadow_on_the_far_wall():
    rig, mono, _, rs_depth, gt = _box_before_wall()
    plain = FITTERS["reproject"]().fit(mono, None, rs_depth, rig)
    depth, support = fill_auto(plain.depth, mono, plain.support, reach=40, median=True)
    shadow = plain.support == Support.OCCLUDED
    assert shadow.sum() > 200 and np.all(gt[shadow] > 2.9)  # the box's shadow is the wall
    assert np.all(support[shadow] == Support.FILLED)
    rel = np.abs(depth - gt) / gt
    assert rel[shadow].max() < 0.01  # the wall's depth, no blend with the box at 1.2 m
    got = (support == Support.FILLED) & np.isfinite(gt)
    assert np.mean(rel[got] > 0.05) < 0.002  # nowhere a smear across the edge


def test_the_strip_outside_the_view_beyond_the_reach_continues_along_its_row():
    # depth changes from row to row (a floor-like plane); the known part's left edge is
    # slanted, so the nearest known pixel in 2-D lies in another row, the row's own does not
    h, w = 80, 120
    yy, xx = np.mgrid[:h, :w]
    truth = (1.0 / (0.4 + 0.004 * yy)).astype(np.float32)
    depth = truth.copy()
    edge = 40 + yy // 2  # the view's left border, slanted
    outside = xx < edge
    depth[outside] = np.nan
    depth[70:, :] = np.nan  # rows without known depth at all
    support = np.where(np.isfinite(depth), Support.OBSERVED, Support.UNKNOWN).astype(np.uint8)
    support[outside] = Support.OUTSIDE
    guide = syn.noise_texture(h, w, 2)
    out, sup = fill_auto(depth, guide, support, reach=6, fill_codes=ALL, rows_beyond_reach=True)
    beyond = outside & (xx < edge - 8)  # farther than the reach from known depth
    beyond[70:] = False
    assert np.all(sup[beyond] == Support.FILLED)
    np.testing.assert_allclose(out[beyond], truth[beyond], rtol=1e-6)  # exactly its row's
    assert np.isnan(out[77:]).all() and np.all(sup[77:, 5] == Support.OUTSIDE)  # no row
    # the 2-D nearest depth (what fill_all gave before) takes another row's: off by > 1 %
    near = fill_nearest(*fill_holes(depth, guide, support, reach=6, fill_codes=ALL), ALL)[0]
    assert np.mean(np.abs(near[beyond] / truth[beyond] - 1) > 0.01) > 0.5
    # only the codes asked for: without OUTSIDE among them, the strip stays unknown
    kept = fill_auto(depth, guide, support, reach=6, rows_beyond_reach=True)[0]
    assert np.isnan(kept[beyond]).all()


def test_inputs_are_checked_as_fill_holes_checks_them():
    d = np.ones((10, 10), np.float32)
    with pytest.raises(InputError, match="reach"):
        fill_auto(d, np.zeros((10, 10, 3), np.uint8), reach=0)
    with pytest.raises(InputError, match="guide"):
        fill_auto(d, np.zeros((9, 10, 3), np.uint8), median=True)


def test_auto_fill_method_median_fills_every_pixel_and_marks_it_filled():
    rig, mono, color, rs_depth, _ = _box_before_wall()
    plain = FITTERS["reproject"]().fit(mono, None, rs_depth, rig)
    res = FITTERS["auto"](fill_method="median").fit(mono, color, rs_depth, rig)
    assert np.isfinite(res.depth).all()
    empty = ~np.isfinite(plain.depth)
    assert np.all(res.support[empty] == Support.FILLED)
    with pytest.raises(InputError, match="fill_method"):
        FITTERS["auto"](fill_method="mean")
