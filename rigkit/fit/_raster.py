"""Numba kernels behind ``rigkit.fit.reproject``: the z-buffer of a projected depth grid.

Private module. Why numba: forward warping is a scatter with a depth test per target pixel, which
numpy can only do with ``np.minimum.at`` (slow, and it leaves salt holes) and OpenCV offers only
as ``registerDepth`` (4-8x slower than rs.align at 4K).

The stages, in the order ``reproject_plan.reproject_depth`` runs them:
- per source row, all in one pass (``prepare_rows``, one task per range of rows): the stand-in
  depths, the projection of every source pixel and the span of target rows of each source row
  (``_raster_project``; a ``Grid``), then here ``full_cells`` and ``border_footprints``;
- here, per band of target rows: ``rasterise`` (the vector cell rows of ``_raster_cells``, the
  scalar cells of ``_raster_scalar``, the footprints) and ``finish`` (the support codes).

Conventions. The source grid is h x w (RealSense depth); the target is H x W (mono). A *cell* is
the square between four neighbouring source pixel centres; it becomes two triangles in the target.
The z-buffer stores ``1 / z_target``: it is affine in the target image for a planar patch, so
linear interpolation inside a triangle is exact for planes, and "nearest wins" is "largest wins"
with 0 meaning empty. The kernels take their arguments in the groups of ``_raster_types``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import light_caches
from ._raster_cells import cell_rows2, cell_rows3, cell_rows4
from ._raster_project import (
    _fill_row,
    _project_row,
    _project_span,
    _rays_of_row,
    _span,
    word_mask,
)
from ._raster_scalar import cell
from ._raster_types import (
    CELL_DONE,
    CELL_IDLE,
    CELL_SCALAR,
    REASON_HOLE,
    REASON_OCCLUDED,
    CellRow,
)


@njit(cache=True, nogil=True)
def full_cells(g, ratio, i0, i1):
    """Cells of rows [i0, i1) of grid ``g``: ``g.full[i+1, j+1]`` when cell (i, j) has four
    known corners within ``ratio`` of each other (both triangles get drawn). ``full`` is
    (h+1) x (w+1) bool, zero-padded by one on each side, so pixel (i, j)'s four cells are
    ``full[i:i+2, j:j+2]``."""
    depth, IZ, full = g.depth, g.IZ, g.full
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
def border_footprints(g, corners, P, shape, ratio, fp, i0, i1):
    """Pixel rows [i0, i1) of grid ``g``: the footprints of the known pixels not surrounded by
    four full cells (border pixels), as lists per row in ``fp`` (a ``Footprints``): row i's are
    ``fp.boxes[i, :fp.count[i]]`` (int32 xmin, xmax, ymin, ymax, clipped to the target of
    ``shape`` (H, W)) and ``fp.izs[i, :fp.count[i]]`` (their 1/z pushed back by ``ratio``).
    corners: the source's corner rays ((h+1) x (w+1) x 2 float32); P: the packed projection
    (``_raster_project.pack``). Built once per call, while these rows are in the cache, so
    ``rasterise`` only paints them (``_footprint_box`` says how)."""
    s = _border_scratch(g.IZ.shape[1])
    c = P.copy()  # scalars from a private copy: no aliasing with the outputs
    for i in range(i0, i1):
        _border_row(g, corners, c, shape, 1.0 / ratio, fp, i, s)


@njit(cache=True, nogil=True)
def prepare_rows(g, rays, P, fallback, corners, shape, ratio, fp, i0, i1):
    """Everything per source row for rows [i0, i1), in one pass while each row is in the
    cache: ``_raster_project.place_rows`` (stand-ins, projection, span), ``full_cells`` and
    ``border_footprints``, the same results as those three one after the other.

    Row r is placed, then cell row r - 1 classified (it needs rows r - 1 and r), then pixel
    row r - 1's footprints (they need cell rows r - 2 and r - 1). So that threads running
    neighbouring ranges need no barrier between the three, each also places the rows just
    outside its range (i0 - 1 and i1) and classifies cell row i0 - 1: the range's neighbours
    compute those too, and both write the same final values (the stand-in row is built in a
    private row first, so no thread ever reads another's half-done row)."""
    depth, fill, U, V, IZ = g.depth, g.fill, g.U, g.V, g.IZ
    h, w = depth.shape
    c = P.copy()  # scalars from a private copy: no aliasing with the outputs
    ray_row = np.empty(w, np.float32)  # a pinhole source's y/z, repeated along a row
    fill_row = np.empty(w, np.float32)
    kn = word_mask(w)
    s = _border_scratch(w)
    inv_ratio = 1.0 / ratio
    p0, p1 = max(i0 - 1, 0), min(i1 + 1, h)
    for r in range(p0, i1 + 1):
        if r < p1:
            _place_row(depth[r], fallback, fill_row, kn, fill[r], rays, r, ray_row, c, U, V, IZ)
            g.lo[r], g.hi[r] = _span(V[r])
        q = r - 1
        if q >= p0 and q < h - 1:
            _full_row(depth[q], depth[q + 1], IZ[q], IZ[q + 1], ratio, g.full[q + 1, 1:])
        if q >= i0 and q < i1:
            _border_row(g, corners, c, shape, inv_ratio, fp, q, s)


@njit(cache=True, inline="always")
def _place_row(d, fallback, own, kn, fill_i, rays, i, ray_row, c, U, V, IZ):
    """Source row i of ``place_rows`` without its span: the stand-ins into the private row
    ``own`` (kn: ``word_mask`` scratch), then copied into ``fill_i`` (final values only: see
    ``prepare_rows``)."""
    _fill_row(d, fallback, own, kn)
    rxi, ryi = _rays_of_row(rays, i, ray_row)
    _project_row(d, rxi, ryi, own, c, U[i], V[i], IZ[i])
    fill_i[:] = own


@njit(cache=True, inline="always")
def _border_scratch(w):
    """Scratch rows of ``_border_row``, allocated once per kernel call: the border-pixel mask
    (uint8, padded to whole 8-byte words, which stay 0), their columns (int32) and their
    corners' rays, depths and projections (11 x w float32)."""
    return word_mask(w), np.empty(w, np.int32), np.empty((11, w), np.float32)


@njit(cache=True, inline="always")
def _border_row(g, corners, c, shape, inv_ratio, fp, i, s):
    """Pixel row i of ``border_footprints`` (c: a private copy of P; s: ``_border_scratch``)."""
    depth, U, V, IZ, full = g.depth, g.U, g.V, g.IZ, g.full
    H, W = shape
    w = IZ.shape[1]
    one = np.uint8(1)
    mask, cols, t = s
    words = mask.view(np.uint64)
    # the two corners' rays and depths of a row's border pixels, gathered, so that one call of
    # the vectorised ``_project_row`` per corner places them all
    rx1, ry1, rx2, ry2, z = t[0], t[1], t[2], t[3], t[4]
    u1, v1, w1, u2, v2, w2 = t[5], t[6], t[7], t[8], t[9], t[10]
    # a uint8 mask in one branch-free (vectorised) loop, then a compaction that skips
    # 8 pixels at a time where none is a border pixel (most of a row): five times faster
    # than one loop with "and"
    iz, f1, f2 = IZ[i], full[i], full[i + 1]
    for j in range(w):
        four = np.uint8(f1[j] & f1[j + 1] & f2[j] & f2[j + 1])
        mask[j] = np.uint8(iz[j] > 0) & (one - four)
    n = 0
    for k in range(mask.shape[0] // 8):
        if words[k] != 0:
            for j in range(8 * k, 8 * k + 8):
                cols[n] = j
                n += mask[j]
    for k in range(n):
        j = cols[k]
        rx1[k], ry1[k] = corners[i + 1, j + 1, 0], corners[i + 1, j + 1, 1]
        rx2[k], ry2[k] = corners[i, j + 1, 0], corners[i, j + 1, 1]
        z[k] = depth[i, j]
    _project_span(z, rx1, ry1, z, c, u1, v1, w1, n)
    _project_span(z, rx2, ry2, z, c, u2, v2, w2, n)
    m = 0
    for k in range(n):
        j = cols[k]
        ok, x0, x1, y0, y1 = _footprint_box(
            (U[i, j], V[i, j]), (u1[k], v1[k], w1[k]), (u2[k], v2[k], w2[k]), H, W
        )
        if ok:
            fp.boxes[i, m, 0], fp.boxes[i, m, 1] = x0, x1
            fp.boxes[i, m, 2], fp.boxes[i, m, 3] = y0, y1
            fp.izs[i, m] = IZ[i, j] * inv_ratio
            m += 1
    fp.count[i] = m


@njit(cache=True, inline="always")
def _footprint_box(centre, c1, c2, H, W):
    """A border pixel's footprint: the box spanned by its corner rays at its own depth, as
    (ok, xmin, xmax, ymin, ymax) clipped to the H x W target, from its centre (u, v) and two
    of its corners (u, v, 1/z; 1/z = 0: not projectable, then ok is False), the lower right and
    the upper right (the box is symmetric about the centre).

    ``rasterise`` paints it after every triangle of its band, stored as a negative, pushed back
    by the jump ratio: it covers the half pixel beyond the outermost centres and wins over
    farther surfaces, but never over the triangles of its own surface, whose interpolated depth
    is better. Footprints compare among themselves by their (pushed-back) 1/z."""
    uc, vc = centre
    u1, v1, w1 = c1
    u2, v2, w2 = c2
    if w1 == 0 or w2 == 0:
        return False, 0, 0, 0, 0
    du = max(abs(u1 - uc), abs(u2 - uc))
    dv = max(abs(v1 - vc), abs(v2 - vc))
    xmin, xmax = max(int(np.ceil(uc - du)), 0), min(int(np.floor(uc + du)), W - 1)
    ymin, ymax = max(int(np.ceil(vc - dv)), 0), min(int(np.floor(vc + dv)), H - 1)
    return True, xmin, xmax, ymin, ymax


@njit(cache=True, inline="always")
def _scatter_row(band, g, lim, i, j0, j1, row, K):
    """Cell row i, cells [j0, j1): paint what ``cell_rowK`` computed into ``row`` (K x K
    pixels per cell, nearest wins) and draw the cells it left one by one
    (``_raster_scalar.cell``); returns how many it painted from ``row``. ``K`` = 0: every
    cell one by one. A literal in each compiled kernel (``rasterise``), so the K x K loop
    unrolls."""
    buf, reason, ylo, yhi = band.buf, band.reason, band.ylo, band.yhi
    depth, fill, U, V, IZ, full = g.depth, g.fill, g.U, g.V, g.IZ, g.full
    done = 0
    for j in range(j0, j1):
        state = row.state[j] if K > 0 else np.uint8(CELL_SCALAR)
        if state == CELL_IDLE:
            continue
        if state == CELL_DONE:
            if K > 2:  # only ``cell_rows3`` and ``cell_rows4`` use the count (``check``)
                done += 1
            x0, y0 = row.at[0, j], row.at[1, j]
            for dy in range(K):
                for dx in range(K):
                    # unconditional (writing 0 or an equal value changes nothing): no branch to
                    # mispredict
                    buf[y0 + dy, x0 + dx] = max(buf[y0 + dy, x0 + dx], row.val[dy * K + dx, j])
        else:
            cell(buf, reason, ylo, yhi, depth, fill, U, V, IZ, full, lim, i, j)
    return done


def rasterise(g, fp, lim, K, band):
    """Z-buffer grid ``g`` into the rows [band.ylo, band.yhi] of ``band.buf`` (H x W float32
    1/z, 0 empty) and ``band.reason``.

    A cell whose triangle corners lie within ``lim.ratio`` of each other in depth draws it,
    with 1/z interpolated. A triangle spanning a larger jump is never drawn; it marks the
    target pixels it would cover as OCCLUDED (the mono camera sees there what the RealSense
    could not); ``reason`` already holds HOLE over the RealSense's field of view
    (``fov_polygon``). A known pixel not surrounded by four fully drawn cells (a border pixel)
    then splats its own footprint (``fp``, from ``border_footprints``), the square between its
    corner rays at its depth, so the half pixel beyond the outermost centres is covered as
    rs.align covers it.

    Full cells of at most K x K target pixels, nearly all of them, are computed a cell row at
    a time in vector lanes (``_raster_cells``); the rest go one by one through
    ``_raster_scalar.cell`` (K = 0: all of them, the reference the tests compare with, in
    ``_raster_reference``).

    Bands of target rows never share a pixel, so threads may run bands at once (nogil).
    One compiled kernel per K, so a process compiles and loads only the K its cameras need:
    compiling all of them took 33 s on first use, one about 10 s.
    """
    if band.yhi - band.ylo + 1 < K or band.buf.shape[1] < K:  # too small for K x K pixels
        K = 0
    if K == 0:
        from ._raster_reference import rasterise0  # loaded only when used (start-up)

        rasterise0(g, fp, lim, band)
    else:
        _RASTERISE[K](g, fp, lim, band)


@njit(cache=True, inline="always")
def rasterise_body(g, fp, lim, band, cell_rows, K):
    """The body of ``rasterise`` for one K (a literal), with its ``cell_rowsK``."""
    buf, ylo, yhi, lo, hi = band.buf, band.ylo, band.yhi, g.lo, g.hi
    h, w = g.depth.shape
    row = CellRow(
        np.zeros((K * K, w - 1), np.float32),
        np.zeros((2, w - 1), np.int32),
        np.zeros(w - 1, np.uint8),
    )
    known = np.empty(w, np.uint8)
    act = word_mask(w - 1)
    starts, stops = np.empty(w, np.int64), np.empty(w, np.int64)
    check = True  # whether the last cell row drawn had no cell in lanes (``cell_rowsK``)
    for i in range(h - 1):
        if min(lo[i], lo[i + 1]) > yhi or max(hi[i], hi[i + 1]) < ylo:
            continue
        # only the cells with a measured corner can draw or mark anything (``cell``): their
        # runs, so the cost of holes follows the measured pixels, not the cells
        nr = _active_runs(g.IZ[i], g.IZ[i + 1], known, act, starts, stops)
        if K > 0:
            cell_rows(g, band, lim, i, starts, stops, nr, row, check)
        done = 0
        for r in range(nr):
            done += _scatter_row(band, g, lim, i, starts[r], stops[r], row, K)
        check = done == 0
    reach = lim.reach
    for i in range(h):  # footprints (``border_footprints``)
        if lo[i] - reach > yhi or hi[i] + reach < ylo:
            continue
        for k in range(fp.count[i]):
            iz = fp.izs[i, k]
            # a box left of the image has xmax < 0: a negative count, no pixels
            b0, n = fp.boxes[i, k, 0], fp.boxes[i, k, 1] + 1 - fp.boxes[i, k, 0]
            for y in range(max(fp.boxes[i, k, 2], ylo), min(fp.boxes[i, k, 3], yhi) + 1):
                # branch-free, unsigned indices: see ``_raster_scalar._quad_window``
                yu = np.uint64(y)
                for x in range(n):
                    xu = np.uint64(b0 + x)
                    old = buf[yu, xu]
                    buf[yu, xu] = -iz if iz > abs(old) else old


# Runs of active cells closer than _GAP are merged, and every run is widened to at least
# _MIN_RUN cells (within its row): LLVM's vector loop needs more than 16 cells (a run of 16 or
# fewer runs scalar, about 30 ns per cell against 4.5 ns, measured). Widened cells have no
# measured corner: the vector pass leaves them idle.
_GAP = 32
_MIN_RUN = 32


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
    m = 0  # widen to _MIN_RUN cells and merge what now lies closer than _GAP
    for r in range(nr):
        b = max(stops[r], min(starts[r] + _MIN_RUN, w - 1))
        a = max(min(starts[r], b - _MIN_RUN), 0)
        if m > 0 and a - stops[m - 1] < _GAP:
            stops[m - 1] = max(stops[m - 1], b)
        else:
            starts[m], stops[m] = a, b
            m += 1
    return m


# One kernel per K, each spelt out at module level: numba's cache keys a closure over other
# jitted functions afresh in every process, so a closure was recompiled on every run (about
# 10 s of a single-frame ``rigkit fit``); these load from the cache.
@njit(cache=True, nogil=True)
def _rasterise2(g, fp, lim, band):
    rasterise_body(g, fp, lim, band, cell_rows2, 2)


@njit(cache=True, nogil=True)
def _rasterise3(g, fp, lim, band):
    rasterise_body(g, fp, lim, band, cell_rows3, 3)


@njit(cache=True, nogil=True)
def _rasterise4(g, fp, lim, band):
    rasterise_body(g, fp, lim, band, cell_rows4, 4)


_RASTERISE = {2: _rasterise2, 3: _rasterise3, 4: _rasterise4}


@njit(cache=True, nogil=True)
def finish(band, codes, ratio):
    """In place on rows [band.ylo, band.yhi]: the 1/z buffer becomes depth (float32 metres,
    NaN unknown; footprints, stored negative and pushed back by ``ratio``, get their own depth
    back) and ``reason`` the support codes ``codes`` = (observed, occluded, hole, outside).
    Returns the number of pixels of each (int64, in that order). Simple loops, so LLVM
    vectorises them."""
    buf, reason, y0, y1 = band.buf, band.reason, band.ylo, band.yhi + 1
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


light_caches(globals())  # cache loads without numba's registry refresh (start-up; see _jit)
