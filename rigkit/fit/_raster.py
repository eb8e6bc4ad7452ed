"""Numba kernels behind ``rigkit.fit.reproject``: project a depth grid and rasterise it z-buffered.

Private module. Why numba: forward warping is a scatter with a depth test per target pixel, which
numpy can only do with ``np.minimum.at`` (slow, and it leaves salt holes) and OpenCV offers only
as ``registerDepth`` (4-8x slower than rs.align at 4K). The cells of one source row are set up
and tested against their candidate pixels in vector lanes (``cell_rowK``), then painted in one
scalar pass; the few cells at holes and edges go one by one (``_cell``).

Conventions. The source grid is h x w (RealSense depth); the target is H x W (mono). A *cell* is
the square between four neighbouring source pixel centres; it becomes two triangles in the target.
The z-buffer stores ``1 / z_target``: it is affine in the target image for a planar patch, so
linear interpolation inside a triangle is exact for planes, and "nearest wins" is "largest wins"
with 0 meaning empty. Projection parameters travel as one float64 vector ``P`` (see
``_raster_project.pack``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import load_registries

# the projection half lives in _raster_project; re-exported so callers use one module
from ._raster_project import (  # noqa: F401
    _project_row,
    known_mean,
    pack,
    project_grid,
    row_fill,
    tilt_matrix,
)

load_registries()  # numba's one-off start-up, without the BLAS check (0.2-0.5 s; see _jit)

# Reason codes for pixels without depth (kept in a uint8 buffer; the larger code wins).
REASON_NONE, REASON_HOLE, REASON_OCCLUDED = 0, 1, 2
_BARY_EPS = -1e-6  # pixels on a shared edge go to both triangles: no cracks from rounding


@njit(cache=True, inline="always")
def _box(x0, x1, x2, x3, y0, y1, y2, y3, W, ylo, yhi, max_side):
    """Integer pixel box of a triangle or quad, clipped to columns [0, W) and rows [ylo, yhi];
    empty (xmin > xmax) when outside or larger than ``max_side`` (a wrap, never a surface)."""
    fx0, fx1 = min(x0, x1, x2, x3), max(x0, x1, x2, x3)
    fy0, fy1 = min(y0, y1, y2, y3), max(y0, y1, y2, y3)
    if fx1 - fx0 > max_side or fy1 - fy0 > max_side:
        return 1, 0, 1, 0
    xmin = max(int(np.ceil(fx0)), 0)
    xmax = min(int(np.floor(fx1)), W - 1)
    ymin = max(int(np.ceil(fy0)), ylo)
    ymax = min(int(np.floor(fy1)), yhi)
    return xmin, xmax, ymin, ymax


@njit(cache=True, inline="always")
def _edges(x0, y0, x1, y1, x2, y2):
    """Edge vectors of triangle (p0, p1, p2) from p0, and its doubled signed area."""
    e1x, e1y, e2x, e2y = x1 - x0, y1 - y0, x2 - x0, y2 - y0
    return e1x, e1y, e2x, e2y, e1x * e2y - e1y * e2x


@njit(cache=True, inline="always")
def _weights(xa, ya, e1x, e1y, e2x, e2y, ia, eps):
    """Barycentric weights (l1, l2) of p1 and p2 at offset (xa, ya) from p0, and whether the
    point is inside, ``eps`` (<= 0) of slack on every side so shared edges belong to both
    triangles. Float64: the scalar paths (``_cell_row`` spells the same tests out in float32)."""
    l1 = (xa * e2y - e2x * ya) * ia
    l2 = (e1x * ya - e1y * xa) * ia
    return (l1 >= eps) & (l2 >= eps) & (1.0 - l1 - l2 >= eps), l1, l2


@njit(cache=True, nogil=True)
def _tri(buf, ylo, yhi, x0, y0, w0, x1, y1, w1, x2, y2, w2, max_side):
    """Rasterise one triangle into rows [ylo, yhi] of the 1/z buffer; the largest 1/z wins."""
    xmin, xmax, ymin, ymax = _box(x0, x1, x2, x2, y0, y1, y2, y2, buf.shape[1], ylo, yhi, max_side)
    if xmin > xmax or ymin > ymax:
        return
    e1x, e1y, e2x, e2y, area = _edges(x0, y0, x1, y1, x2, y2)
    if abs(area) < 1e-12:
        return
    ia = 1.0 / area
    d1, d2 = w1 - w0, w2 - w0
    for y in range(ymin, ymax + 1):
        for x in range(xmin, xmax + 1):
            inside, l1, l2 = _weights(x - x0, y - y0, e1x, e1y, e2x, e2y, ia, _BARY_EPS)
            if inside:
                iz = w0 + l1 * d1 + l2 * d2
                if iz > buf[y, x]:
                    buf[y, x] = iz


@njit(cache=True, inline="always")
def _quad(buf, ylo, yhi, ua, va, wa, ub, vb, wb, uc, vc, wc, ud, vd, wd, max_side):
    """Rasterise the cell a b / c d as triangles (a, b, c) and (b, d, c) over one bounding box:
    the common case, so it gets its own loop (one box, one pass, no call per triangle)."""
    xmin, xmax, ymin, ymax = _box(ua, ub, uc, ud, va, vb, vc, vd, buf.shape[1], ylo, yhi, max_side)
    if xmin > xmax or ymin > ymax:
        return
    e1x, e1y, e2x, e2y, area1 = _edges(ua, va, ub, vb, uc, vc)
    f1x, f1y, f2x, f2y, area2 = _edges(ub, vb, ud, vd, uc, vc)
    if abs(area1) < 1e-12 or abs(area2) < 1e-12:
        _tri(buf, ylo, yhi, ua, va, wa, ub, vb, wb, uc, vc, wc, max_side)
        _tri(buf, ylo, yhi, ub, vb, wb, ud, vd, wd, uc, vc, wc, max_side)
        return
    i1, i2 = 1.0 / area1, 1.0 / area2
    dw1b, dw1c, dw2d, dw2c = wb - wa, wc - wa, wd - wb, wc - wb
    for y in range(ymin, ymax + 1):
        for x in range(xmin, xmax + 1):
            # weights of b and c in (a, b, c), else of d and c in (b, d, c)
            in1, l1, l2 = _weights(x - ua, y - va, e1x, e1y, e2x, e2y, i1, _BARY_EPS)
            if in1:
                iz = wa + l1 * dw1b + l2 * dw1c
            else:
                in2, m1, m2 = _weights(x - ub, y - vb, f1x, f1y, f2x, f2y, i2, _BARY_EPS)
                if in2:
                    iz = wb + m1 * dw2d + m2 * dw2c
                else:
                    continue
            if iz > buf[y, x]:
                buf[y, x] = iz


@njit(cache=True, inline="always")
def _occlude(reason, ylo, yhi, x0, y0, x1, y1, x2, y2, max_side, min_open):
    """Mark a triangle that spans a depth jump OCCLUDED, if it opens in the target: its
    doubled signed area (the source grid's orientation, counter-clockwise in image axes, is
    positive) exceeds ``min_open`` (1.5 times a source triangle's at the nominal scale). A
    triangle that opens is stretched by the parallax between its near and far corners: the
    target pixels it covers see past the nearer surface's edge, where the RealSense could not.
    One that is only sheared (along the baseline, an edge parallel to it) or folded (the near
    surface moving over the far one) hides nothing the target can see: marking those drew a
    band one source pixel wide along every such edge."""
    if (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) > min_open:
        _mark(reason, ylo, yhi, REASON_OCCLUDED, x0, y0, x1, y1, x2, y2, max_side)


@njit(cache=True, nogil=True)
def _mark(reason, ylo, yhi, code, x0, y0, x1, y1, x2, y2, max_side):
    """Raise ``reason`` to ``code`` over one triangle (no depth test)."""
    W = reason.shape[1]
    xmin, xmax, ymin, ymax = _box(x0, x1, x2, x2, y0, y1, y2, y2, W, ylo, yhi, max_side)
    if xmin > xmax or ymin > ymax:
        return
    e1x, e1y, e2x, e2y, area = _edges(x0, y0, x1, y1, x2, y2)
    if abs(area) < 1e-12:
        return
    ia = 1.0 / area
    for y in range(ymin, ymax + 1):
        for x in range(xmin, xmax + 1):
            if _weights(x - x0, y - y0, e1x, e1y, e2x, e2y, ia, _BARY_EPS)[0]:
                if reason[y, x] < code:
                    reason[y, x] = code


@njit(cache=True, inline="always")
def _smooth(za, zb, zc, ratio):
    """True when three known source depths lie within a factor ``ratio`` of each other (in
    float32, as ``_full_row`` and ``idle_cells`` test it, so all three decide alike)."""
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


@njit(cache=True, nogil=True)
def full_cells(depth, IZ, ratio, full, i0, i1):
    """Cells of rows [i0, i1): ``full[i+1, j+1]`` when cell (i, j) has four known corners
    within ``ratio`` of each other (both triangles get drawn). ``full`` is (h+1) x (w+1) bool,
    zero-padded by one on each side, so pixel (i, j)'s four cells are ``full[i:i+2, j:j+2]``."""
    h, w = depth.shape
    for i in range(i0, min(i1, h - 1)):
        _full_row(depth[i], depth[i + 1], IZ[i], IZ[i + 1], ratio, full[i + 1, 1:])


@njit(cache=True, inline="always")
def _full_row(da, db, ia, ib, ratio, out):
    """One row of ``full_cells``: ``_smooth`` on both triangles, without branches (``&``, not
    ``and``), so LLVM vectorises it. Depths are read unguarded: where a corner is unknown the
    mask is False whatever they hold."""
    r32 = np.float32(ratio)
    for j in range(da.shape[0] - 1):
        za, zb, zc, zd = da[j], da[j + 1], db[j], db[j + 1]
        known = (ia[j] > 0) & (ia[j + 1] > 0) & (ib[j] > 0) & (ib[j + 1] > 0)
        lo1, lo2 = min(za, zb, zc), min(zb, zd, zc)
        ok1 = (lo1 > 0.0) & (max(za, zb, zc) <= lo1 * r32)
        ok2 = (lo2 > 0.0) & (max(zb, zd, zc) <= lo2 * r32)
        out[j] = known & ok1 & ok2


@njit(cache=True, nogil=True)
def border_footprints(depth, corners, P, U, V, IZ, full, ratio, H, W, count, boxes, izs, i0, i1):
    """Pixel rows [i0, i1): the footprints of the known pixels not surrounded by four full
    cells (border pixels), as lists per row: row i's are ``boxes[i, :count[i]]`` (int32 xmin,
    xmax, ymin, ymax, clipped to the H x W target) and ``izs[i, :count[i]]`` (their 1/z pushed
    back by ``ratio``, float64). Built once per call, while these rows are in the cache, so
    ``rasterise`` only paints them (``_footprint`` says how)."""
    w = IZ.shape[1]
    inv_ratio = 1.0 / ratio
    one = np.uint8(1)
    w8 = (w + 7) // 8 * 8
    mask = np.zeros(w8, np.uint8)  # padded to whole 8-byte words, which stay 0
    words = mask.view(np.uint64)
    cols = np.empty(w, np.int32)
    # the two corners' rays and depths of a row's border pixels, gathered, so that one call of
    # the vectorised ``_project_row`` per corner places them all
    t = np.empty((11, w), np.float32)
    rx1, ry1, rx2, ry2, z, u1, v1, w1, u2, v2, w2 = (
        t[0],
        t[1],
        t[2],
        t[3],
        t[4],
        t[5],
        t[6],
        t[7],
        t[8],
        t[9],
        t[10],
    )
    c = P.copy()  # scalars from a private copy: no aliasing with the outputs
    for i in range(i0, i1):
        # a uint8 mask in one branch-free (vectorised) loop, then a compaction that skips
        # 8 pixels at a time where none is a border pixel (most of a row): five times faster
        # than one loop with "and"
        iz, f1, f2 = IZ[i], full[i], full[i + 1]
        for j in range(w):
            four = np.uint8(f1[j] & f1[j + 1] & f2[j] & f2[j + 1])
            mask[j] = np.uint8(iz[j] > 0) & (one - four)
        n = 0
        for k in range(w8 // 8):
            if words[k] != 0:
                for j in range(8 * k, 8 * k + 8):
                    cols[n] = j
                    n += mask[j]
        for k in range(n):
            j = cols[k]
            rx1[k], ry1[k] = corners[i + 1, j + 1, 0], corners[i + 1, j + 1, 1]
            rx2[k], ry2[k] = corners[i, j + 1, 0], corners[i, j + 1, 1]
            z[k] = depth[i, j]
        _project_row(z[:n], rx1[:n], ry1[:n], z[:n], c, u1[:n], v1[:n], w1[:n])
        _project_row(z[:n], rx2[:n], ry2[:n], z[:n], c, u2[:n], v2[:n], w2[:n])
        m = 0
        for k in range(n):
            j = cols[k]
            ok, x0, x1, y0, y1 = _footprint_box(
                U[i, j], V[i, j], u1[k], v1[k], w1[k], u2[k], v2[k], w2[k], H, W
            )
            if ok:
                boxes[i, m, 0], boxes[i, m, 1], boxes[i, m, 2], boxes[i, m, 3] = x0, x1, y0, y1
                izs[i, m] = IZ[i, j] * inv_ratio
                m += 1
        count[i] = m


_MIN_AREA = 1e-3  # px²: thinner cells take the scalar float64 path, where rounding is harmless


@njit(cache=True, inline="always")
def _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, K, dy0, dy1):
    """Cell row i (the cells between source rows i and i + 1), all cells at once, for the
    full cells no larger than ``K`` x ``K`` target pixels: the 1/z each of the ``K`` x ``K``
    pixels from (x0, y0) gets from the cell's triangles (a b c) and (b d c), 0 where it is
    outside both. Into ``val`` ((K*K + 3) x (w-1) float32): rows 0 .. K*K-1 the values (row-major
    over the K x K pixels), then x0, y0 and a flag: 1 done here; 0 the cell needs ``_cell``
    (``idle_cells`` then sets 2 where that would do nothing).

    Only the pixel rows dy0 .. dy1 - 1 of the K x K (x0, y0 and the flag with the first).
    Branch-free, so LLVM vectorises it over the cells (16 lanes of float32), as long as a loop
    writes at most about seven rows of ``val`` (more, and it stays scalar: 20x slower, measured),
    hence one call per pixel row for K > 2. ``K``, dy0 and dy1 are literals at each call
    (``cell_row2`` .. ``cell_row4``), so the loops over the K x K unroll. (x0, y0) is the
    cell's box corner clamped so that all K x K pixels lie in the image and in rows
    [ylo, yhi]: writing 0 to a pixel outside the cell then leaves it as it was. The same
    barycentric tests as ``_quad`` (shared edges belong to both triangles), in float32 on
    coordinates relative to the cell's own corners: the rounding stays near 1e-7 of the
    tolerance's 1e-6 for cells of at least ``_MIN_AREA``."""
    eps = np.float32(_BARY_EPS)
    zero, one = np.float32(0.0), np.float32(1.0)
    side, fk = np.float32(max_side), np.float32(K)
    xhi, ylo_, yhi_ = np.float32(W - K), np.float32(ylo), np.float32(yhi - K + 1)
    min_area = np.float32(_MIN_AREA)
    # views from column j0, indexed from 0: an index that numba cannot prove non-negative
    # gets a wraparound select, which stops LLVM vectorising the loop (16x fewer vector ops)
    u0, u1, v0, v1 = U[i, j0:], U[i + 1, j0:], V[i, j0:], V[i + 1, j0:]
    iz0, iz1, fl = IZ[i, j0:], IZ[i + 1, j0:], full[i + 1, j0 + 1 :]
    # val is 2-D: a view would have a runtime stride (no vector stores); an unsigned index
    # has no wraparound either
    ju0 = np.uint64(j0)
    for j in range(j1 - j0):
        jv = ju0 + np.uint64(j)
        ua, ub, uc, ud = u0[j], u0[j + 1], u1[j], u1[j + 1]
        va, vb, vc, vd = v0[j], v0[j + 1], v1[j], v1[j + 1]
        wa, wb, wc, wd = iz0[j], iz0[j + 1], iz1[j], iz1[j + 1]
        fx0, fx1 = min(min(ua, ub), min(uc, ud)), max(max(ua, ub), max(uc, ud))
        fy0, fy1 = min(min(va, vb), min(vc, vd)), max(max(va, vb), max(vc, vd))
        xmin, xmax, ymin, ymax = np.ceil(fx0), np.floor(fx1), np.ceil(fy0), np.floor(fy1)
        e1x, e1y, e2x, e2y, area1 = _edges(ua, va, ub, vb, uc, vc)
        f1x, f1y, f2x, f2y, area2 = _edges(ub, vb, ud, vd, uc, vc)
        ok = fl[j] & (abs(area1) >= min_area) & (abs(area2) >= min_area)
        ok = ok & (fx1 - fx0 <= side) & (fy1 - fy0 <= side)
        ok = ok & (xmax - xmin < fk) & (ymax - ymin < fk)
        i1 = one / (area1 if ok else one)
        i2 = one / (area2 if ok else one)
        x0 = min(max(xmin, zero), xhi) if ok else zero
        y0 = min(max(ymin, ylo_), yhi_) if ok else ylo_
        ax, ay, bx, by = x0 - ua, y0 - va, x0 - ub, y0 - vb  # small and exact: near each other
        d1b, d1c, d2d, d2c = wb - wa, wc - wa, wd - wb, wc - wb
        for dy in range(dy0, dy1):
            for dx in range(K):
                fdx, fdy = np.float32(dx), np.float32(dy)
                # the tests of ``_weights``, spelled out in float32 (its 1.0 would make them
                # float64 and halve the lanes)
                xa, ya, xb, yb = ax + fdx, ay + fdy, bx + fdx, by + fdy
                l1 = (xa * e2y - e2x * ya) * i1  # weight of b in (a, b, c)
                l2 = (e1x * ya - e1y * xa) * i1  # weight of c
                in1 = (l1 >= eps) & (l2 >= eps) & (one - l1 - l2 >= eps)
                m1 = (xb * f2y - f2x * yb) * i2  # weight of d in (b, d, c)
                m2 = (f1x * yb - f1y * xb) * i2  # weight of c
                in2 = (m1 >= eps) & (m2 >= eps) & (one - m1 - m2 >= eps)
                iz = (wa + l1 * d1b + l2 * d1c) if in1 else (wb + m1 * d2d + m2 * d2c)
                x, y = x0 + fdx, y0 + fdy
                inbox = (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax)
                val[dy * K + dx, jv] = iz if ok & (in1 | in2) & inbox else zero
        if dy0 == 0:
            val[K * K, jv] = x0
            val[K * K + 1, jv] = y0
            val[K * K + 2, jv] = one if ok else zero


@njit(cache=True, nogil=True)
def idle_cells(U, IZ, fill, i, j0, j1, ratio, flags):
    """Cell row i: set ``flags[j]`` (float32, 0 where ``_cell_row`` left the cell) to 2 where
    ``_cell`` would do nothing: at most two known corners, and no stand-in depth jump with a
    known nearest corner to mark (``_hides``). The same float32 tests as ``_smooth`` and
    ``_hides``, so both decide alike. (Its own loop: with these
    rows added, ``_cell_row`` reads too many arrays for LLVM to vectorise it.)"""
    zero, r32 = np.float32(0.0), np.float32(ratio)
    iz0, iz1, u0, u1 = IZ[i, j0:], IZ[i + 1, j0:], U[i, j0:], U[i + 1, j0:]  # see ``_cell_row``
    f0, f1, fg = fill[i, j0:], fill[i + 1, j0:], flags[j0:]
    for j in range(j1 - j0):
        wa, wb, wc, wd = iz0[j], iz0[j + 1], iz1[j], iz1[j + 1]
        ua, ub, uc, ud = u0[j], u0[j + 1], u1[j], u1[j + 1]
        nk = (wa > zero) + (wb > zero) + (wc > zero) + (wd > zero)
        placed = (ua == ua) & (ub == ub) & (uc == uc) & (ud == ud)
        fa, fb, fc, fd = f0[j], f0[j + 1], f1[j], f1[j + 1]
        ka, kb, kc, kd = wa > zero, wb > zero, wc > zero, wd > zero
        lo1, lo2 = min(min(fa, fb), fc), min(min(fb, fd), fc)
        sm1 = (lo1 > zero) & (max(max(fa, fb), fc) <= lo1 * r32)
        sm2 = (lo2 > zero) & (max(max(fb, fd), fc) <= lo2 * r32)
        near1 = (ka & (fa == lo1)) | (kb & (fb == lo1)) | (kc & (fc == lo1))
        near2 = (kb & (fb == lo2)) | (kd & (fd == lo2)) | (kc & (fc == lo2))
        marks = placed & (((sm1 ^ True) & near1) | ((sm2 ^ True) & near2))
        idle = (fg[j] == zero) & (nk <= 2) & (marks ^ True)
        fg[j] = np.float32(2.0) if idle else fg[j]


@njit(cache=True, nogil=True)
def cell_row2(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val):
    """``_cell_row`` for K = 2 (targets up to about 1.6x the source's pixel density)."""
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 2, 0, 2)


@njit(cache=True, nogil=True)
def cell_row3(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val):
    """``_cell_row`` for K = 3 (up to about 2.5x)."""
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 3, 0, 1)
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 3, 1, 2)
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 3, 2, 3)


@njit(cache=True, nogil=True)
def cell_row4(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val):
    """``_cell_row`` for K = 4 (up to about 3.3x; denser targets take the scalar path more)."""
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 4, 0, 1)
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 4, 1, 2)
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 4, 2, 3)
    _cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val, 4, 3, 4)


def cells_per_side(scale: float) -> int:
    """K for ``rasterise``: the K x K target pixels a full cell covers at most, at a target
    with ``scale`` times the source's pixel density (a cell's box spans about ``scale`` pixels,
    some more on slanted surfaces, hence the 20 % margin). Larger cells take the scalar path."""
    return int(min(4, max(2, int(1.2 * scale) + 1)))


@njit(cache=True, nogil=True)
def row_span(V, lo, hi, i0, i1):
    """Rows [i0, i1): the smallest and largest target row each source row's placed pixels
    reach, into ``lo`` and ``hi`` (float64, +inf / -inf for a row with none)."""
    inf = np.float32(np.inf)
    for i in range(i0, i1):
        row = V[i]
        # float32 selects that skip NaN (every comparison with NaN is False): no branches;
        # four partial minima and maxima, so the additions do not wait on each other
        a0 = a1 = a2 = a3 = inf
        b0 = b1 = b2 = b3 = -inf
        w4 = row.shape[0] // 4 * 4
        for j in range(0, w4, 4):
            v0, v1, v2, v3 = row[j], row[j + 1], row[j + 2], row[j + 3]
            a0, a1 = (v0 if v0 < a0 else a0), (v1 if v1 < a1 else a1)
            a2, a3 = (v2 if v2 < a2 else a2), (v3 if v3 < a3 else a3)
            b0, b1 = (v0 if v0 > b0 else b0), (v1 if v1 > b1 else b1)
            b2, b3 = (v2 if v2 > b2 else b2), (v3 if v3 > b3 else b3)
        for j in range(w4, row.shape[0]):
            v = row[j]
            a0 = v if v < a0 else a0
            b0 = v if v > b0 else b0
        lo[i], hi[i] = min(a0, a1, a2, a3), max(b0, b1, b2, b3)


@njit(cache=True, inline="always")
def _cell(buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, i, j, ratio, max_side, min_open):
    """Draw cell (i, j): its smooth triangles, or mark what it covers as OCCLUDED / HOLE."""
    ua, ub, uc, ud = U[i, j], U[i, j + 1], U[i + 1, j], U[i + 1, j + 1]
    va, vb, vc, vd = V[i, j], V[i, j + 1], V[i + 1, j], V[i + 1, j + 1]
    wa, wb, wc, wd = IZ[i, j], IZ[i, j + 1], IZ[i + 1, j], IZ[i + 1, j + 1]
    if full[i + 1, j + 1]:
        _quad(buf, ylo, yhi, ua, va, wa, ub, vb, wb, uc, vc, wc, ud, vd, wd, max_side)
        return
    za, zb, zc, zd = depth[i, j], depth[i, j + 1], depth[i + 1, j], depth[i + 1, j + 1]
    nk = (wa > 0) + (wb > 0) + (wc > 0) + (wd > 0)
    if nk == 4:
        # one diagonal failed: try the other too, a corner beyond an edge spoils only its own
        # triangles; the triangles spanning the edge mark the pixels behind it as occluded
        if _smooth(za, zb, zc, ratio):
            _tri(buf, ylo, yhi, ua, va, wa, ub, vb, wb, uc, vc, wc, max_side)
        else:
            _occlude(reason, ylo, yhi, ua, va, ub, vb, uc, vc, max_side, min_open)
        if _smooth(zb, zd, zc, ratio):
            _tri(buf, ylo, yhi, ub, vb, wb, ud, vd, wd, uc, vc, wc, max_side)
        else:
            _occlude(reason, ylo, yhi, ub, vb, ud, vd, uc, vc, max_side, min_open)
        if _smooth(za, zb, zd, ratio):
            _tri(buf, ylo, yhi, ua, va, wa, ub, vb, wb, ud, vd, wd, max_side)
        if _smooth(za, zd, zc, ratio):
            _tri(buf, ylo, yhi, ua, va, wa, ud, vd, wd, uc, vc, wc, max_side)
        return
    if nk == 3:  # the one triangle of known corners, if smooth
        if wa == 0:
            if _smooth(zb, zd, zc, ratio):
                _tri(buf, ylo, yhi, ub, vb, wb, ud, vd, wd, uc, vc, wc, max_side)
        elif wb == 0:
            if _smooth(za, zd, zc, ratio):
                _tri(buf, ylo, yhi, ua, va, wa, ud, vd, wd, uc, vc, wc, max_side)
        elif wc == 0:
            if _smooth(za, zb, zd, ratio):
                _tri(buf, ylo, yhi, ua, va, wa, ub, vb, wb, ud, vd, wd, max_side)
        elif _smooth(za, zb, zc, ratio):
            _tri(buf, ylo, yhi, ua, va, wa, ub, vb, wb, uc, vc, wc, max_side)
    if ua == ua and ub == ub and uc == uc and ud == ud:  # all placed (not NaN)
        # A RealSense hole beside an occluding edge (where one imager could not see): with
        # the stand-in depths (the far side, ``row_fill``), a triangle that still spans a jump
        # from a measured nearer corner covers what that surface hides (``_hides``). The rest
        # of a hole is already HOLE: the field-of-view polygon, see ``fov_polygon``.
        fa, fb, fc, fd = fill[i, j], fill[i, j + 1], fill[i + 1, j], fill[i + 1, j + 1]
        if _hides(fa, fb, fc, wa, wb, wc, ratio):
            _occlude(reason, ylo, yhi, ua, va, ub, vb, uc, vc, max_side, min_open)
        if _hides(fb, fd, fc, wb, wd, wc, ratio):
            _occlude(reason, ylo, yhi, ub, vb, ud, vd, uc, vc, max_side, min_open)


@njit(cache=True, inline="always")
def _footprint_box(uc, vc, u1, v1, w1, u2, v2, w2, H, W):
    """A border pixel's footprint: the box spanned by its corner rays at its own depth, as
    (ok, xmin, xmax, ymin, ymax) clipped to the H x W target, from its centre (uc, vc) and two
    of its corners (u, v, 1/z; 1/z = 0: not projectable, then ok is False), the lower right and
    the upper right (the box is symmetric about the centre).

    ``rasterise`` paints it after every triangle of its band, stored as a negative, pushed back
    by the jump ratio: it covers the half pixel beyond the outermost centres and wins over
    farther surfaces, but never over the triangles of its own surface, whose interpolated depth
    is better. Footprints compare among themselves by their (pushed-back) 1/z."""
    if w1 == 0 or w2 == 0:
        return False, 0, 0, 0, 0
    du = max(abs(u1 - uc), abs(u2 - uc))
    dv = max(abs(v1 - vc), abs(v2 - vc))
    xmin, xmax = max(int(np.ceil(uc - du)), 0), min(int(np.floor(uc + du)), W - 1)
    ymin, ymax = max(int(np.ceil(vc - dv)), 0), min(int(np.floor(vc + dv)), H - 1)
    return True, xmin, xmax, ymin, ymax


@njit(cache=True, inline="always")
def _scatter_row(
    buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, i, j0, j1, ratio, max_side, min_open, val,
    K,
):  # fmt: skip
    """Cell row i: paint what ``cell_rowK`` computed (K x K pixels per cell, nearest wins) and
    draw the cells it left one by one (``_cell``). ``K`` = 0: every cell one by one. A constant
    in each compiled copy (``_scatter_for``), so the K x K loop unrolls."""
    kk = K * K
    for j in range(j0, j1):
        flag = val[kk + 2, j] if K > 0 else 0.0
        if flag == 2.0:
            continue
        if flag == 1.0:
            x0, y0 = int(val[kk, j]), int(val[kk + 1, j])
            for dy in range(K):
                for dx in range(K):
                    # unconditional (writing 0 or an equal value changes nothing): no branch to
                    # mispredict
                    buf[y0 + dy, x0 + dx] = max(buf[y0 + dy, x0 + dx], val[dy * K + dx, j])
        else:
            _cell(
                buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, i, j, ratio, max_side, min_open
            )


def _scatter_for(K):
    """``_scatter_row`` compiled for one K (a constant of the closure, so its loops unroll)."""

    @njit(cache=True, nogil=True)
    def scatter_row(
        buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, i, j0, j1, ratio, max_side, min_open,
        val,
    ):  # fmt: skip
        _scatter_row(
            buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, i, j0, j1, ratio, max_side,
            min_open, val, K,
        )  # fmt: skip

    return scatter_row


def rasterise(
    depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open, reach, K,
    buf, reason, ylo, yhi,
):  # fmt: skip
    """Z-buffer the source grid into rows [ylo, yhi] of ``buf`` (H x W float32 1/z, 0 empty)
    and ``reason``.

    A cell whose triangle corners lie within ``ratio`` of each other in depth draws it, with
    1/z interpolated. A triangle spanning a larger jump is never drawn; it marks the target
    pixels it would cover as OCCLUDED (the mono camera sees there what the RealSense could
    not); ``reason`` already holds HOLE over the RealSense's field of view (``fov_polygon``).
    A known pixel not surrounded by four fully drawn cells (a border pixel) then splats its
    own footprint, the square between its corner rays at its depth, so the half pixel beyond
    the outermost centres is covered as rs.align covers it.

    Full cells of at most K x K target pixels, nearly all of them, are computed a cell row at
    a time in vector lanes (``cell_rowK``); the rest go one by one through ``_cell`` (K = 0:
    all of them, the reference the tests compare with). fill: the stand-in depths of
    ``row_fill``; full: ``full_cells``; fcount, fbox, fiz: ``border_footprints``; lo, hi:
    ``row_span(V)``; reach: how far (target rows) a footprint may lie from its pixel row's span;
    min_open: the doubled target area (px²) a jump triangle must exceed to mark OCCLUDED
    (``_occlude``).

    Bands of target rows never share a pixel, so threads may run bands at once (nogil).
    One compiled kernel per K (``_RASTERISE``), so a process compiles only the K its cameras
    need: compiling all of them took 33 s on first use, one about 10 s.
    """
    if yhi - ylo + 1 < K or buf.shape[1] < K:  # a band or image too small for K x K pixels
        K = 0
    _RASTERISE[K](
        depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open, reach,
        buf, reason, ylo, yhi,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _rasterise(
    depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open, reach,
    buf, reason, ylo, yhi, cell_row, scatter_row, K,
):  # fmt: skip
    """The body of ``rasterise`` for one K (a literal), with its ``cell_rowK`` and
    ``scatter_rowK``."""
    h, w = depth.shape
    W = buf.shape[1]
    val = np.zeros((K * K + 3, w - 1), np.float32)
    known = np.empty(w, np.uint8)
    w8 = (w - 1 + 7) // 8 * 8
    act = np.zeros(w8, np.uint8)  # padded to whole 8-byte words, which stay 0
    starts, stops = np.empty(w, np.int64), np.empty(w, np.int64)
    for i in range(h - 1):
        if min(lo[i], lo[i + 1]) > yhi or max(hi[i], hi[i + 1]) < ylo:
            continue
        # only the cells with a measured corner can draw or mark anything (``_cell``): their
        # runs, so the cost of holes follows the measured pixels, not the cells
        nr = _active_runs(IZ[i], IZ[i + 1], known, act, starts, stops)
        for r in range(nr):
            j0, j1 = starts[r], stops[r]
            if K > 0:
                cell_row(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val)
                idle_cells(U, IZ, fill, i, j0, j1, ratio, val[K * K + 2])
            scatter_row(
                buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, i, j0, j1, ratio, max_side,
                min_open, val,
            )  # fmt: skip
    for i in range(h):  # footprints (``border_footprints``)
        if lo[i] - reach > yhi or hi[i] + reach < ylo:
            continue
        for k in range(fcount[i]):
            iz = fiz[i, k]
            for y in range(max(fbox[i, k, 2], ylo), min(fbox[i, k, 3], yhi) + 1):
                for x in range(fbox[i, k, 0], fbox[i, k, 1] + 1):
                    if iz > abs(buf[y, x]):
                        buf[y, x] = -iz


_GAP = 16  # runs of active cells closer than this are merged: one vector width of idle cells


@njit(cache=True, inline="always")
def _active_runs(iz0, iz1, known, act, starts, stops):
    """The runs [starts[r], stops[r]) of the cells between pixel rows iz0 and iz1 (1/z, 0
    unknown) with at least one measured corner; returns their number. Runs less than ``_GAP``
    cells apart are merged (the cells between are idle: cheaper to pass through than to start
    a run). A branch-free mask first (vectorised), then a scan that skips 8 cells at a time
    where all are inactive or all active; ``act`` is padded to whole 8-byte words of 0."""
    w = iz0.shape[0]
    zero = np.float32(0.0)
    for j in range(w):
        known[j] = np.uint8(iz0[j] > zero) | np.uint8(iz1[j] > zero)
    for j in range(w - 1):
        act[j] = known[j] | known[j + 1]
    words = act.view(np.uint64)
    all_on = np.uint64(0x0101010101010101)
    nr, on = 0, False
    for k in range(words.shape[0]):
        wv = words[k]
        if (wv == 0 and not on) or (wv == all_on and on):
            continue
        for j in range(8 * k, 8 * k + 8):
            a = act[j] != 0
            if a and not on:
                if nr > 0 and j - stops[nr - 1] < _GAP:
                    nr -= 1  # reopen the previous run
                else:
                    starts[nr] = j
                on = True
            elif on and not a:
                stops[nr] = j
                nr += 1
                on = False
    if on:
        stops[nr] = w - 1
        nr += 1
    return nr


@njit(cache=True, nogil=True)
def _no_cells(U, V, IZ, full, i, j0, j1, W, ylo, yhi, max_side, val):
    """The ``cell_rowK`` of K = 0: every cell goes through ``_cell``."""


# One kernel per K, each a module-level function: numba's cache keys a closure over other
# jitted functions afresh in every process, so a closure (the earlier ``_rasterise_for``) was
# recompiled on every run (about 10 s of a single-frame ``rigkit fit``); these load from the cache.
_SCATTER = {k: _scatter_for(k) for k in (0, 2, 3, 4)}
_scatter0, _scatter2, _scatter3, _scatter4 = (_SCATTER[k] for k in (0, 2, 3, 4))


@njit(cache=True, nogil=True)
def _rasterise0(
    depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open, reach,
    buf, reason, ylo, yhi,
):  # fmt: skip
    _rasterise(
        depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open,
        reach, buf, reason, ylo, yhi, _no_cells, _scatter0, 0,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _rasterise2(
    depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open, reach,
    buf, reason, ylo, yhi,
):  # fmt: skip
    _rasterise(
        depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open,
        reach, buf, reason, ylo, yhi, cell_row2, _scatter2, 2,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _rasterise3(
    depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open, reach,
    buf, reason, ylo, yhi,
):  # fmt: skip
    _rasterise(
        depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open,
        reach, buf, reason, ylo, yhi, cell_row3, _scatter3, 3,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _rasterise4(
    depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open, reach,
    buf, reason, ylo, yhi,
):  # fmt: skip
    _rasterise(
        depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open,
        reach, buf, reason, ylo, yhi, cell_row4, _scatter4, 4,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def finish(buf, reason, codes, ratio, y0, y1):
    """In place on rows [y0, y1): the 1/z buffer becomes depth (float32 metres, NaN unknown;
    footprints, stored negative and pushed back by ``ratio``, get their own depth back) and
    ``reason`` the support codes ``codes`` = (observed, occluded, hole, outside). Returns the
    number of pixels of each (int64, in that order). Simple loops, so LLVM vectorises them."""
    W = buf.shape[1]
    observed, occluded, hole, outside = codes[0], codes[1], codes[2], codes[3]
    one, back, nan = np.float32(1.0), np.float32(-1.0 / ratio), np.float32(np.nan)
    n_obs, n_occ, n_hole = 0, 0, 0
    for y in range(y0, y1):
        for x in range(W):
            iz = buf[y, x]
            buf[y, x] = one / iz if iz > 0 else (back / iz if iz < 0 else nan)
        for x in range(W):
            obs = buf[y, x] == buf[y, x]
            r = reason[y, x]
            n_obs += obs
            n_occ += (r == REASON_OCCLUDED) & (not obs)
            n_hole += (r == REASON_HOLE) & (not obs)
            reason[y, x] = (
                observed
                if obs
                else (occluded if r == REASON_OCCLUDED else (hole if r == REASON_HOLE else outside))
            )
    n_out = (y1 - y0) * W - n_obs - n_occ - n_hole
    return np.array([n_obs, n_occ, n_hole, n_out], np.int64)


def fov_polygon(U, V) -> np.ndarray:
    """The RealSense frame's border as placed in the target (h x w float32 U, V, stand-in
    depths for unknown pixels): an (N, 2) float64 polygon, for ``cv2.fillPoly``."""
    u = np.concatenate([U[0, :], U[1:, -1], U[-1, -2::-1], U[-2:0:-1, 0]])
    v = np.concatenate([V[0, :], V[1:, -1], V[-1, -2::-1], V[-2:0:-1, 0]])
    ok = np.isfinite(u) & np.isfinite(v)
    return np.clip(np.stack([u[ok], v[ok]], axis=1).astype(np.float64), -1e6, 1e6)


_RASTERISE = {0: _rasterise0, 2: _rasterise2, 3: _rasterise3, 4: _rasterise4}
