"""The scalar path's pixel loops (issue 12, round 6): ``_quad`` in windows of ``_WIN`` pixels,
``_tri_at`` and ``_mark`` over row views, the footprint paint over row views. Each is checked
pixel for pixel against the same tests written out in plain Python, one pixel at a time, on
targets narrower than a window, with boxes cut by the image's borders, and with footprint
boxes that lie wholly left of the image (a negative slice end would wrap round the row)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from rigkit.fit import _raster
from rigkit.fit._raster_scalar import _BARY_EPS, _WIN, _mark, _quad, _tri_at
from rigkit.fit._raster_types import Band, Footprints, Grid, Limits


def _inside(x, y, p0, p1, p2):
    """The barycentric test of ``_raster_scalar._weights`` (float64), or None if degenerate."""
    e1x, e1y, e2x, e2y = p1[0] - p0[0], p1[1] - p0[1], p2[0] - p0[0], p2[1] - p0[1]
    area = e1x * e2y - e1y * e2x
    if abs(area) < 1e-12:
        return None
    ia = 1.0 / area
    xa, ya = x - p0[0], y - p0[1]
    l1 = (xa * e2y - e2x * ya) * ia
    l2 = (e1x * ya - e1y * xa) * ia
    ok = l1 >= _BARY_EPS and l2 >= _BARY_EPS and 1.0 - l1 - l2 >= _BARY_EPS
    return ok, p0[2] + l1 * (p1[2] - p0[2]) + l2 * (p2[2] - p0[2])


def _box(pts, W, H):
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    x0, x1 = max(int(np.ceil(min(xs))), 0), min(int(np.floor(max(xs))), W - 1)
    y0, y1 = max(int(np.ceil(min(ys))), 0), min(int(np.floor(max(ys))), H - 1)
    return x0, x1, y0, y1


def _quad_ref(buf, a, b, c, d):
    """``_quad`` one pixel at a time, with branches (the code before the windows)."""
    H, W = buf.shape
    if _inside(0, 0, a, b, c) is None or _inside(0, 0, b, d, c) is None:
        pytest.skip("degenerate cell")  # not drawn by these scenes
    x0, x1, y0, y1 = _box((a, b, c, d), W, H)
    for y in range(y0, y1 + 1):
        for x in range(x0, x1 + 1):
            in1, iz = _inside(x, y, a, b, c)
            if not in1:
                in2, iz = _inside(x, y, b, d, c)
                if not in2:
                    continue
            if iz > buf[y, x]:
                buf[y, x] = iz


@njit(cache=False)
def _draw(buf, reason, cells, max_side):
    H = buf.shape[0]
    for k in range(cells.shape[0]):
        a = (cells[k, 0], cells[k, 1], cells[k, 2])
        b = (cells[k, 3], cells[k, 4], cells[k, 5])
        c = (cells[k, 6], cells[k, 7], cells[k, 8])
        d = (cells[k, 9], cells[k, 10], cells[k, 11])
        _quad(buf, 0, H - 1, a, b, c, d, max_side)
        _tri_at(buf, 0, H - 1, b[0], b[1], 2.0, d[0], d[1], 2.5, c[0], c[1], 3.0, max_side)
        _mark(reason, 0, H - 1, 2, a[0], a[1], b[0], b[1], c[0], c[1], max_side)


def _cells(rng, W, H, size):
    """Jittered near-squares of about ``size`` px on a grid, apart from each other (so no
    cell hides another's pixels), many cut by a border of the image."""
    out = []
    step = 1.7 * size
    for y in np.arange(-0.6 * size, H, step) + rng.uniform(0, 0.5):
        for x in np.arange(-0.6 * size, W, step) + rng.uniform(0, 0.5):
            j = rng.uniform(-0.3, 0.3, 8) * size / 4
            s = size * rng.uniform(0.8, 1.2)
            a = (x + j[0], y + j[1], rng.uniform(0.2, 1.0))
            b = (x + s + j[2], y + j[3], rng.uniform(0.2, 1.0))
            c = (x + j[4], y + s + j[5], rng.uniform(0.2, 1.0))
            d = (x + s + j[6], y + s + j[7], rng.uniform(0.2, 1.0))
            out.append([*a, *b, *c, *d])
    return np.array(out, np.float64)


@pytest.mark.parametrize("W", [5, _WIN, 37])
@pytest.mark.parametrize("size", [1.7, 7.7, 19.0])
def test_the_windowed_pixel_loops_equal_one_pixel_at_a_time(W, size):
    rng = np.random.default_rng(W * 100 + int(size * 10))
    H = 47
    cells = _cells(rng, W, H, size)
    buf = np.zeros((H, W), np.float32)
    reason = np.zeros((H, W), np.uint8)
    _draw(buf, reason, cells, 100.0)
    want = np.zeros((H, W), np.float32)
    want_r = np.zeros((H, W), np.uint8)
    for row in cells:
        a, b, c, d = (tuple(row[3 * k : 3 * k + 3]) for k in range(4))
        _quad_ref(want, a, b, c, d)
        # the triangle and the mark, one pixel at a time
        t = ((b[0], b[1], 2.0), (d[0], d[1], 2.5), (c[0], c[1], 3.0))
        x0, x1, y0, y1 = _box(t, W, H)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                ok, iz = _inside(x, y, *t)
                if ok and iz > want[y, x]:
                    want[y, x] = iz
        m = ((a[0], a[1], 0.0), (b[0], b[1], 0.0), (c[0], c[1], 0.0))
        x0, x1, y0, y1 = _box(m, W, H)
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                if _inside(x, y, *m)[0]:
                    want_r[y, x] = max(want_r[y, x], 2)
    assert np.count_nonzero(want) > 0.2 * want.size  # the scene draws
    np.testing.assert_array_equal(buf, want)
    np.testing.assert_array_equal(reason, want_r)


def test_footprints_paint_their_box_and_nothing_for_a_box_outside_the_image():
    h, w, H, W = 2, 3, 12, 20
    nan = np.full((h, w), np.nan, np.float32)
    g = Grid(
        nan,
        *(np.zeros((h, w), np.float32) for _ in range(4)),
        np.zeros((h + 1, w + 1), np.bool_),
        np.zeros(h),
        np.full(h, H - 1.0),
    )
    boxes = np.zeros((h, w, 4), np.int32)
    izs = np.zeros((h, w))
    # row 0: a box inside (x 3..6, y 2..4) and one wholly left of the image (xmax -3), as
    # ``_footprint_box`` clips it; row 1: one wholly right of it (xmin W + 2)
    boxes[0, 0], izs[0, 0] = (3, 6, 2, 4), 0.5
    boxes[0, 1], izs[0, 1] = (0, -3, 5, 8), 0.9
    boxes[1, 0], izs[1, 0] = (W + 2, W - 1, 5, 8), 0.9
    fp = Footprints(np.array([2, 1], np.int64), boxes, izs)
    buf = np.zeros((H, W), np.float32)
    buf[3, 5] = 1.0  # a triangle's value wins over the footprint
    buf[4, 6] = 0.2  # a farther one does not
    lim = Limits(1.05, 100.0, 1.0, 3.0)
    _raster.rasterise(g, fp, lim, 2, Band(buf, np.zeros((H, W), np.uint8), 0, H - 1))
    want = np.zeros((H, W), np.float32)
    want[2:5, 3:7] = -0.5
    want[3, 5] = 1.0
    np.testing.assert_array_equal(buf, want)
