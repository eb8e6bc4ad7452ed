"""The scalar float64 path of the z-buffer: one cell at a time (private module).

``cell`` draws one cell of the source grid exactly: its smooth triangles with 1/z interpolated,
or, for a triangle spanning a depth jump, the OCCLUDED mark. The fast path (``_raster_cells``)
sends here only the cells it does not compute in vector lanes (holes, edges, large or thin
cells); the reference path (``_raster_reference``, K = 0) sends every cell, and the tests compare
the two. A vertex travels as a tuple (u, v, 1/z) of target column, row and inverse depth.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._raster_types import REASON_OCCLUDED

_BARY_EPS = -1e-6  # pixels on a shared edge go to both triangles: no cracks from rounding
_WIN = 8  # pixels per window of ``_quad``: one AVX-512 vector of float64


@njit(cache=True, inline="always")
def _box(xs, ys, W, ylo, yhi, max_side):
    """Integer pixel box of a triangle or quad (corner coordinates ``xs``, ``ys``: 4-tuples),
    clipped to columns [0, W) and rows [ylo, yhi]; empty (xmin > xmax) when outside or larger
    than ``max_side`` (a wrap, never a surface)."""
    fx0, fx1 = min(xs[0], xs[1], xs[2], xs[3]), max(xs[0], xs[1], xs[2], xs[3])
    fy0, fy1 = min(ys[0], ys[1], ys[2], ys[3]), max(ys[0], ys[1], ys[2], ys[3])
    if fx1 - fx0 > max_side or fy1 - fy0 > max_side:
        return 1, 0, 1, 0
    xmin = max(int(np.ceil(fx0)), 0)
    xmax = min(int(np.floor(fx1)), W - 1)
    ymin = max(int(np.ceil(fy0)), ylo)
    ymax = min(int(np.floor(fy1)), yhi)
    return xmin, xmax, ymin, ymax


@njit(cache=True, inline="always")
def edges(x0, y0, x1, y1, x2, y2):
    """Edge vectors of triangle (p0, p1, p2) from p0, and its doubled signed area."""
    e1x, e1y, e2x, e2y = x1 - x0, y1 - y0, x2 - x0, y2 - y0
    return e1x, e1y, e2x, e2y, e1x * e2y - e1y * e2x


@njit(cache=True, inline="always")
def _weights(xa, ya, e1x, e1y, e2x, e2y, ia, eps):
    """Barycentric weights (l1, l2) of p1 and p2 at offset (xa, ya) from p0, and whether the
    point is inside, ``eps`` (<= 0) of slack on every side so shared edges belong to both
    triangles. Float64 (``_raster_cells._cell_row`` spells the same tests out in float32)."""
    l1 = (xa * e2y - e2x * ya) * ia
    l2 = (e1x * ya - e1y * xa) * ia
    return (l1 >= eps) & (l2 >= eps) & (1.0 - l1 - l2 >= eps), l1, l2


@njit(cache=True, inline="always")
def _tri(buf, ylo, yhi, a, b, c, max_side):
    """Rasterise triangle (a, b, c) into rows [ylo, yhi] of the 1/z buffer; the largest 1/z
    wins. (Unpacks the vertices for ``_tri_at``, which numba calls rather than inlines.)"""
    _tri_at(buf, ylo, yhi, a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2], max_side)


@njit(cache=True, nogil=True)
def _tri_at(buf, ylo, yhi, x0, y0, w0, x1, y1, w1, x2, y2, w2, max_side):
    """``_tri`` on the vertices' coordinates (u, v, 1/z each)."""
    xmin, xmax, ymin, ymax = _box(
        (x0, x1, x2, x2), (y0, y1, y2, y2), buf.shape[1], ylo, yhi, max_side
    )
    if xmin > xmax or ymin > ymax:
        return
    e1x, e1y, e2x, e2y, area = edges(x0, y0, x1, y1, x2, y2)
    if abs(area) < 1e-12:
        return
    ia = 1.0 / area
    d1, d2 = w1 - w0, w2 - w0
    for y in range(ymin, ymax + 1):
        yu = np.uint64(y)  # unsigned indices: see ``_quad_window``
        for k in range(xmax + 1 - xmin):
            xu = np.uint64(xmin + k)
            inside, l1, l2 = _weights(xmin + k - x0, y - y0, e1x, e1y, e2x, e2y, ia, _BARY_EPS)
            iz = w0 + l1 * d1 + l2 * d2
            old = buf[yu, xu]
            buf[yu, xu] = iz if inside & (iz > old) else old


@njit(cache=True, inline="always")
def _quad(buf, ylo, yhi, a, b, c, d, max_side):
    """Rasterise the cell a b / c d as triangles (a, b, c) and (b, d, c) over one bounding box:
    the common case, so it gets its own loop (one box, one pass, no call per triangle)."""
    ua, va, wa = a
    ub, vb, wb = b
    uc, vc, wc = c
    ud, vd, wd = d
    xmin, xmax, ymin, ymax = _box(
        (ua, ub, uc, ud), (va, vb, vc, vd), buf.shape[1], ylo, yhi, max_side
    )
    if xmin > xmax or ymin > ymax:
        return
    e1x, e1y, e2x, e2y, area1 = edges(ua, va, ub, vb, uc, vc)
    f1x, f1y, f2x, f2y, area2 = edges(ub, vb, ud, vd, uc, vc)
    if abs(area1) < 1e-12 or abs(area2) < 1e-12:
        _tri(buf, ylo, yhi, a, b, c, max_side)
        _tri(buf, ylo, yhi, b, d, c, max_side)
        return
    i1, i2 = 1.0 / area1, 1.0 / area2
    dw1b, dw1c, dw2d, dw2c = wb - wa, wc - wa, wd - wb, wc - wb
    # Windows of _WIN pixels, each one branch-free loop of a literal length, which LLVM turns
    # into vector lanes (float64; the same tests and values as one pixel at a time): a loop
    # over a row's 8 or so pixels never reached its vector body, and the branches cost more
    # than the arithmetic. A window is shifted left at the image's right border; its pixels
    # outside the box keep their value.
    W = buf.shape[1]
    t1, t2 = (e1x, e1y, e2x, e2y, i1), (f1x, f1y, f2x, f2y, i2)
    w3 = (wa, dw1b, dw1c, wb, dw2d, dw2c)
    for y in range(ymin, ymax + 1):
        for xs in range(xmin, xmax + 1, _WIN):
            if W >= _WIN:
                x0 = min(xs, W - _WIN)
                _quad_window(buf, _WIN, x0, y, xmin, xmax, a, b, t1, t2, w3)
            else:  # a target narrower than a window, pixel by pixel
                for x in range(xs, min(xs + _WIN, xmax + 1)):
                    _quad_window(buf, 1, x, y, xmin, xmax, a, b, t1, t2, w3)


@njit(cache=True, inline="always")
def _quad_window(buf, n, x0, y, xmin, xmax, a, b, t1, t2, w3):
    """``_quad`` on the n pixels of row y from column x0 (in the image). Unsigned indices: an
    index numba cannot prove non-negative gets a wraparound select, which stops the
    vectoriser (a view of the row would do too, but creating one costs more than the few
    pixels of a small triangle's row); n is a literal at the fast call, so the loop becomes
    vector lanes."""
    ua, va = a[0], a[1]
    ub, vb = b[0], b[1]
    e1x, e1y, e2x, e2y, i1 = t1
    f1x, f1y, f2x, f2y, i2 = t2
    wa, dw1b, dw1c, wb, dw2d, dw2c = w3
    yu, x0u = np.uint64(y), np.uint64(x0)
    for k in range(n):
        x = x0 + k
        # weights of b and c in (a, b, c), else of d and c in (b, d, c)
        in1, l1, l2 = _weights(x - ua, y - va, e1x, e1y, e2x, e2y, i1, _BARY_EPS)
        in2, m1, m2 = _weights(x - ub, y - vb, f1x, f1y, f2x, f2y, i2, _BARY_EPS)
        iz = (wa + l1 * dw1b + l2 * dw1c) if in1 else (wb + m1 * dw2d + m2 * dw2c)
        xu = x0u + np.uint64(k)
        old = buf[yu, xu]
        hit = (x >= xmin) & (x <= xmax) & (in1 | in2) & (iz > old)
        buf[yu, xu] = iz if hit else old


@njit(cache=True, inline="always")
def _occlude(reason, ylo, yhi, a, b, c, lim):
    """Mark a triangle that spans a depth jump OCCLUDED, if it opens in the target: its
    doubled signed area (the source grid's orientation, counter-clockwise in image axes, is
    positive) exceeds ``lim.min_open`` (1.5 times a source triangle's at the nominal scale). A
    triangle that opens is stretched by the parallax between its near and far corners: the
    target pixels it covers see past the nearer surface's edge, where the RealSense could not.
    One that is only sheared (along the baseline, an edge parallel to it) or folded (the near
    surface moving over the far one) hides nothing the target can see: marking those drew a
    band one source pixel wide along every such edge."""
    x0, y0, x1, y1, x2, y2 = a[0], a[1], b[0], b[1], c[0], c[1]
    if (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) > lim.min_open:
        _mark(reason, ylo, yhi, REASON_OCCLUDED, x0, y0, x1, y1, x2, y2, lim.max_side)


@njit(cache=True, nogil=True)
def _mark(reason, ylo, yhi, code, x0, y0, x1, y1, x2, y2, max_side):
    """Raise ``reason`` to ``code`` over triangle (x0, y0), (x1, y1), (x2, y2) (no depth
    test)."""
    W = reason.shape[1]
    xmin, xmax, ymin, ymax = _box((x0, x1, x2, x2), (y0, y1, y2, y2), W, ylo, yhi, max_side)
    if xmin > xmax or ymin > ymax:
        return
    e1x, e1y, e2x, e2y, area = edges(x0, y0, x1, y1, x2, y2)
    if abs(area) < 1e-12:
        return
    ia = 1.0 / area
    for y in range(ymin, ymax + 1):
        yu = np.uint64(y)  # branch-free, unsigned indices: see ``_quad_window``
        for k in range(xmax + 1 - xmin):
            xu = np.uint64(xmin + k)
            inside = _weights(xmin + k - x0, y - y0, e1x, e1y, e2x, e2y, ia, _BARY_EPS)[0]
            old = reason[yu, xu]
            reason[yu, xu] = code if inside & (old < code) else old


@njit(cache=True, inline="always")
def _smooth(za, zb, zc, ratio):
    """True when three known source depths lie within a factor ``ratio`` of each other (in
    float32, as ``_raster._full_row`` and ``_raster_cells.idle_cells`` test it, so all three
    decide alike)."""
    lo = min(za, zb, zc)
    return lo > 0.0 and max(za, zb, zc) <= lo * np.float32(ratio)


@njit(cache=True, inline="always")
def _hides(fa, fb, fc, wa, wb, wc, ratio):
    """True when the triangle of stand-in depths fa, fb, fc (``row_fill``; a measured pixel's
    own depth) spans a jump and its nearest corner was measured (1/z wa, wb or wc > 0): a
    nearer surface of the depth map then hides, from the RealSense, what the triangle covers
    in the target. A jump between stand-ins alone is no evidence of anything nearer: inside
    sparse depth it drew OCCLUDED streaks across whole holes (issue 12)."""
    if _smooth(fa, fb, fc, ratio):
        return False
    lo = min(fa, fb, fc)
    return (wa > 0 and fa == lo) or (wb > 0 and fb == lo) or (wc > 0 and fc == lo)


@njit(cache=True, inline="always")
def cell(buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, lim, i, j):
    """Draw cell (i, j) of the grid (``_raster_types.Grid``'s arrays) into rows [ylo, yhi] of
    ``buf`` and ``reason``: its smooth triangles, or mark what it covers as OCCLUDED.

    The one kernel that takes the arrays one by one rather than as a ``Grid`` and a ``Band``:
    it runs once per cell, and each field read from a named tuple of arrays costs a reference
    count increment and decrement there that numba does not prune across the calls below
    (8.5 % more time for the scalar path on the real 4K case, measured)."""
    ratio, max_side = lim.ratio, lim.max_side
    ua, ub, uc, ud = U[i, j], U[i, j + 1], U[i + 1, j], U[i + 1, j + 1]
    va, vb, vc, vd = V[i, j], V[i, j + 1], V[i + 1, j], V[i + 1, j + 1]
    wa, wb, wc, wd = IZ[i, j], IZ[i, j + 1], IZ[i + 1, j], IZ[i + 1, j + 1]
    a, b, c, d = (ua, va, wa), (ub, vb, wb), (uc, vc, wc), (ud, vd, wd)
    if full[i + 1, j + 1]:
        _quad(buf, ylo, yhi, a, b, c, d, max_side)
        return
    za, zb, zc, zd = depth[i, j], depth[i, j + 1], depth[i + 1, j], depth[i + 1, j + 1]
    nk = (wa > 0) + (wb > 0) + (wc > 0) + (wd > 0)
    if nk == 4:
        # one diagonal failed: try the other too, a corner beyond an edge spoils only its own
        # triangles; the triangles spanning the edge mark the pixels behind it as occluded
        if _smooth(za, zb, zc, ratio):
            _tri(buf, ylo, yhi, a, b, c, max_side)
        else:
            _occlude(reason, ylo, yhi, a, b, c, lim)
        if _smooth(zb, zd, zc, ratio):
            _tri(buf, ylo, yhi, b, d, c, max_side)
        else:
            _occlude(reason, ylo, yhi, b, d, c, lim)
        if _smooth(za, zb, zd, ratio):
            _tri(buf, ylo, yhi, a, b, d, max_side)
        if _smooth(za, zd, zc, ratio):
            _tri(buf, ylo, yhi, a, d, c, max_side)
        return
    if nk == 3:  # the one triangle of known corners, if smooth
        if wa == 0:
            if _smooth(zb, zd, zc, ratio):
                _tri(buf, ylo, yhi, b, d, c, max_side)
        elif wb == 0:
            if _smooth(za, zd, zc, ratio):
                _tri(buf, ylo, yhi, a, d, c, max_side)
        elif wc == 0:
            if _smooth(za, zb, zd, ratio):
                _tri(buf, ylo, yhi, a, b, d, max_side)
        elif _smooth(za, zb, zc, ratio):
            _tri(buf, ylo, yhi, a, b, c, max_side)
    if ua == ua and ub == ub and uc == uc and ud == ud:  # all placed (not NaN)
        # A RealSense hole beside an occluding edge (where one imager could not see): with
        # the stand-in depths (the far side, ``row_fill``), a triangle that still spans a jump
        # from a measured nearer corner covers what that surface hides (``_hides``). The rest
        # of a hole is already HOLE: the field-of-view polygon, see ``_raster.fov_polygon``.
        fa, fb, fc, fd = fill[i, j], fill[i, j + 1], fill[i + 1, j], fill[i + 1, j + 1]
        if _hides(fa, fb, fc, wa, wb, wc, ratio):
            _occlude(reason, ylo, yhi, a, b, c, lim)
        if _hides(fb, fd, fc, wb, wd, wc, ratio):
            _occlude(reason, ylo, yhi, b, d, c, lim)
