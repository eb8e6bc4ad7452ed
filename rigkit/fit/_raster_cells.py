"""The vector path of the z-buffer: a cell row at a time in float32 lanes (private module).

Nearly every cell is full (four known corners, no jump) and covers at most K x K target pixels.
``cell_row2`` .. ``cell_row4`` compute, for a run of such cells of one cell row, the 1/z each of
the K x K pixels gets (0 outside the cell) into a ``CellRow``; ``_raster`` then paints them with
an unconditional max. ``idle_cells`` marks the cells the scalar path would leave untouched, so
they cost nothing. docs/reproject.md ("Cell rows in vector lanes", and the decisions on
unsigned indices) says why the loops are written as they are.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import light_caches
from ._raster_scalar import _BARY_EPS, edges
from ._raster_types import CELL_DONE, CELL_IDLE, CELL_SCALAR

_MIN_AREA = 1e-3  # px²: thinner cells take the scalar float64 path, where rounding is harmless


@njit(cache=True, inline="always")
def _corner_box(ua, ub, uc, ud, va, vb, vc, vd):
    """The float box (xmin, xmax, ymin, ymax) of a cell's four placed corners (NaN where a
    corner is not placed: every comparison with it is False)."""
    fx0, fx1 = min(min(ua, ub), min(uc, ud)), max(max(ua, ub), max(uc, ud))
    fy0, fy1 = min(min(va, vb), min(vc, vd)), max(max(va, vb), max(vc, vd))
    return fx0, fx1, fy0, fy1


@njit(cache=True, inline="always")
def _beside(box, xlast, ylo, yhi):
    """Whether a ``_corner_box`` lies wholly left or right of columns [0, xlast] or above or
    below rows [ylo, yhi] (float32): such a cell draws and marks nothing there."""
    fx0, fx1, fy0, fy1 = box
    return (fx1 < np.float32(0.0)) | (fx0 > xlast) | (fy1 < ylo) | (fy0 > yhi)


@njit(cache=True, inline="always")
def _cell_row(g, band, max_side, i, j0, j1, row, K, dy0, dy1):
    """Cell row i of grid ``g`` (the cells between source rows i and i + 1), cells [j0, j1)
    at once, for the full cells no larger than ``K`` x ``K`` target pixels: the 1/z each of
    the ``K`` x ``K`` pixels from (x0, y0) gets from the cell's triangles (a b c) and (b d c),
    0 where it is outside both, into ``row.val`` (row-major over the K x K pixels); (x0, y0)
    into ``row.at``; ``row.state`` CELL_DONE, or CELL_SCALAR where the cell needs
    ``_raster_scalar.cell``.

    Only the pixel rows dy0 .. dy1 - 1 of the K x K (``at`` and ``state`` with the first).
    Branch-free, so LLVM vectorises it over the cells (16 lanes of float32), as long as a loop
    writes at most about seven rows of values (more, and it stays scalar: 20x slower,
    measured), hence one call per pixel row for K > 2. ``K``, dy0 and dy1 are literals at each
    call, so the loops over the K x K unroll. (x0, y0) is the cell's box corner clamped so that
    all K x K pixels lie in the image and in the band's rows: writing 0 to a pixel outside the
    cell then leaves it as it was. The same barycentric tests as ``_raster_scalar._quad``
    (shared edges belong to both triangles), in float32 on coordinates relative to the cell's
    own corners: the rounding stays near 1e-7 of the tolerance's 1e-6 for cells of at least
    ``_MIN_AREA``."""
    eps = np.float32(_BARY_EPS)
    zero, one = np.float32(0.0), np.float32(1.0)
    W = band.buf.shape[1]
    side, fk = np.float32(max_side), np.float32(K)
    xhi, ylo_, yhi_ = np.float32(W - K), np.float32(band.ylo), np.float32(band.yhi - K + 1)
    xlast, ylast = np.float32(W - 1), np.float32(band.yhi)
    min_area = np.float32(_MIN_AREA)
    # views from column j0, indexed from 0: an index that numba cannot prove non-negative
    # gets a wraparound select, which stops LLVM vectorising the loop (16x fewer vector ops)
    U, V, IZ = g.U, g.V, g.IZ
    u0, u1, v0, v1 = U[i, j0:], U[i + 1, j0:], V[i, j0:], V[i + 1, j0:]
    iz0, iz1, fl = IZ[i, j0:], IZ[i + 1, j0:], g.full[i + 1, j0 + 1 :]
    # the outputs are indexed with an unsigned offset rather than viewed: a view of a 2-D
    # array would have a runtime stride (no vector stores)
    val, at, state = row.val, row.at, row.state
    ju0 = np.uint64(j0)
    for j in range(j1 - j0):
        jv = ju0 + np.uint64(j)
        ua, ub, uc, ud = u0[j], u0[j + 1], u1[j], u1[j + 1]
        va, vb, vc, vd = v0[j], v0[j + 1], v1[j], v1[j + 1]
        wa, wb, wc, wd = iz0[j], iz0[j + 1], iz1[j], iz1[j + 1]
        fx0, fx1, fy0, fy1 = _corner_box(ua, ub, uc, ud, va, vb, vc, vd)
        xmin, xmax, ymin, ymax = np.ceil(fx0), np.floor(fx1), np.ceil(fy0), np.floor(fy1)
        e1x, e1y, e2x, e2y, area1 = edges(ua, va, ub, vb, uc, vc)
        f1x, f1y, f2x, f2y, area2 = edges(ub, vb, ud, vd, uc, vc)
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
            at[0, jv] = np.int32(x0)
            at[1, jv] = np.int32(y0)
            # a cell wholly beside the image or the band draws and marks nothing there,
            # whatever its kind: idle, neither painted nor sent to the scalar path (NaN
            # corners compare False: such a cell keeps its state)
            out = _beside((fx0, fx1, fy0, fy1), xlast, ylo_, ylast)
            state[jv] = (
                np.uint8(CELL_IDLE)
                if out
                else (np.uint8(CELL_DONE) if ok else np.uint8(CELL_SCALAR))
            )


@njit(cache=True, inline="always")
def _none_fit(g, band, i, j0, j1, K, state):
    """Whether no full cell of [j0, j1) of cell row i has a box of at most K pixels a side, so
    that ``_cell_row`` would compute none of them; if so, their states are set as it would set
    them (CELL_IDLE wholly beside the image or the band, else CELL_SCALAR). A looser test than
    ``_cell_row``'s (no area or side limits), so a run it passes over holds no cell that
    ``_cell_row`` would draw. One vectorised count first: into 4K, the real 640x480 frame's
    cells are 8 pixels a side and none fits, and the K x K lanes cost 3.6 ms for nothing."""
    U, V, fl = g.U, g.V, g.full[i + 1, j0 + 1 :]
    u0, u1, v0, v1 = U[i, j0:], U[i + 1, j0:], V[i, j0:], V[i + 1, j0:]  # see ``_cell_row``
    fk = np.float32(K)
    n = 0
    for j in range(j1 - j0):
        fx0, fx1, fy0, fy1 = _corner_box(
            u0[j], u0[j + 1], u1[j], u1[j + 1], v0[j], v0[j + 1], v1[j], v1[j + 1]
        )
        fits = (np.floor(fx1) - np.ceil(fx0) < fk) & (np.floor(fy1) - np.ceil(fy0) < fk)
        n += np.int32(fl[j] & fits)
    if n > 0:
        return False
    xlast, ylo, yhi = np.float32(band.buf.shape[1] - 1), np.float32(band.ylo), np.float32(band.yhi)
    st = state[j0:]
    for j in range(j1 - j0):
        box = _corner_box(u0[j], u0[j + 1], u1[j], u1[j + 1], v0[j], v0[j + 1], v1[j], v1[j + 1])
        out = _beside(box, xlast, ylo, yhi)
        st[j] = np.uint8(CELL_IDLE) if out else np.uint8(CELL_SCALAR)
    return True


@njit(cache=True, nogil=True)
def idle_cells(g, i, j0, j1, ratio, state):
    """Cell row i: set ``state[j]`` (CELL_SCALAR where ``_cell_row`` left the cell) to
    CELL_IDLE where ``_raster_scalar.cell`` would do nothing: at most two known corners, and
    no stand-in depth jump with a known nearest corner to mark (``_hides``). The same float32
    tests as ``_smooth`` and ``_hides``, so both decide alike. (Its own loop: with these rows
    added, ``_cell_row`` reads too many arrays for LLVM to vectorise it.)"""
    zero, r32 = np.float32(0.0), np.float32(ratio)
    scalar, idle = np.uint8(CELL_SCALAR), np.uint8(CELL_IDLE)
    IZ, U, fill = g.IZ, g.U, g.fill
    iz0, iz1, u0, u1 = IZ[i, j0:], IZ[i + 1, j0:], U[i, j0:], U[i + 1, j0:]  # see ``_cell_row``
    f0, f1, st = fill[i, j0:], fill[i + 1, j0:], state[j0:]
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
        is_idle = (st[j] == scalar) & (nk <= 2) & (marks ^ True)
        st[j] = idle if is_idle else st[j]


# ``cell_rowsK``: ``_cell_row`` and ``idle_cells`` over every run [starts[r], stops[r]) of cell
# row i, r < nr, in one call per row: a call per run cost about 150 ns (its arguments' reference
# counts), more than the cells of a short run, and hole-heavy rows have many short runs.
# ``check`` (``_raster.rasterise_body``: the previous cell row had no cell in lanes): test each
# run with ``_none_fit`` first (K > 2), which costs about 1 ms of a clean 4K frame where cells
# do fit, so only rows after a row where none did pay it.
@njit(cache=True, nogil=True)
def cell_rows2(g, band, lim, i, starts, stops, nr, row, check):
    """Cells of up to 2 x 2 target pixels (targets up to about 1.6x the source's density)."""
    for r in range(nr):
        j0, j1 = starts[r], stops[r]
        _cell_row(g, band, lim.max_side, i, j0, j1, row, 2, 0, 2)
        idle_cells(g, i, j0, j1, lim.ratio, row.state)


@njit(cache=True, nogil=True)
def cell_rows3(g, band, lim, i, starts, stops, nr, row, check):
    """Cells of up to 3 x 3 target pixels (up to about 2.5x)."""
    for r in range(nr):
        j0, j1 = starts[r], stops[r]
        if not (check and _none_fit(g, band, i, j0, j1, 3, row.state)):
            _cell_row(g, band, lim.max_side, i, j0, j1, row, 3, 0, 1)
            _cell_row(g, band, lim.max_side, i, j0, j1, row, 3, 1, 2)
            _cell_row(g, band, lim.max_side, i, j0, j1, row, 3, 2, 3)
        idle_cells(g, i, j0, j1, lim.ratio, row.state)


@njit(cache=True, nogil=True)
def cell_rows4(g, band, lim, i, starts, stops, nr, row, check):
    """Cells of up to 4 x 4 target pixels (up to about 3.3x; denser targets take the scalar
    path more)."""
    for r in range(nr):
        j0, j1 = starts[r], stops[r]
        if not (check and _none_fit(g, band, i, j0, j1, 4, row.state)):
            _cell_row(g, band, lim.max_side, i, j0, j1, row, 4, 0, 1)
            _cell_row(g, band, lim.max_side, i, j0, j1, row, 4, 1, 2)
            _cell_row(g, band, lim.max_side, i, j0, j1, row, 4, 2, 3)
            _cell_row(g, band, lim.max_side, i, j0, j1, row, 4, 3, 4)
        idle_cells(g, i, j0, j1, lim.ratio, row.state)


def cells_per_side(scale: float) -> int:
    """K for ``_raster.rasterise``: the K x K target pixels a full cell covers at most, at a
    target with ``scale`` times the source's pixel density. A cell spans about ``scale``
    pixels, so its box holds at most int(scale) + 1 of them a side; slanted surfaces stretch
    some cells beyond that, and those take the scalar path. That costs less than a larger K
    for every cell (the vector pass and the painting grow with K²): the fastest K, timed at
    scales 1.5-4.3 on a clean, a hole-heavy and a real scene, changes from 2 to 3 at about
    1.95-2.1 and from 3 to 4 at about 2.8-3.1 (docs/reproject.md, round 7)."""
    return int(min(4, max(2, int(scale + 0.05) + 1)))


light_caches(globals())  # cache loads without numba's registry refresh (see _jit)
