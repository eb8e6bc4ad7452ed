"""Numba kernels of ``rigkit.fit.reproject``, part 1: the projection (private module).

A target camera and the source-to-target transform travel as one float64 vector ``P`` (see
``pack``; the kernels read it by the named offsets below). ``project_grid`` places every source
pixel in the target with the full OpenCV lens model; ``row_fill`` gives unknown pixels a
stand-in depth so that holes can be placed too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import light_caches

# Layout of the parameter vector P (numba reads these module constants as literals).
_FX, _FY, _CX, _CY, _SKEW = 0, 1, 2, 3, 4
_DIST = 5  # 12 coefficients, OpenCV's order:
_K1, _K2, _P1, _P2, _K3, _K4, _K5, _K6, _S1, _S2, _S3, _S4 = range(_DIST, _DIST + 12)
_TILT = 17  # 9 entries, row-major 3 x 3
_R2MAX, _HAS_DIST, _HAS_TILT = 26, 27, 28
_R = 29  # 9 entries: the source-to-target rotation, row-major
_T = 38  # 3 entries: the translation (metres)
_P_LEN = 41

# fastmath without "nnan"/"ninf": NaN marks unknown depth and must keep its meaning; and without
# "contract" (fused multiply-add), so the vectorised loops place pixels bit for bit where the
# scalar loop did (checked on the benchmark scenes): a pixel on a triangle's edge stays in it
_FAST = {"nsz", "arcp", "afn", "reassoc"}


def tilt_matrix(tau_x: float, tau_y: float) -> np.ndarray:
    """OpenCV's tilted-sensor matrix (computeTiltProjectionMatrix), 3 x 3 float64."""
    cx, sx, cy, sy = np.cos(tau_x), np.sin(tau_x), np.cos(tau_y), np.sin(tau_y)
    rot_x = np.array([[1, 0, 0], [0, cx, sx], [0, -sx, cx]])
    rot_y = np.array([[cy, 0, -sy], [0, 1, 0], [sy, 0, cy]])
    rxy = rot_y @ rot_x
    proj_z = np.array([[rxy[2, 2], 0, -rxy[0, 2]], [0, rxy[2, 2], -rxy[1, 2]], [0, 0, 1]])
    return proj_z @ rxy


def pack(K, dist, R, t, r2max: float) -> np.ndarray:
    """The float64 parameter vector of a target camera (K 3x3, OpenCV dist of any length) and the
    source-to-target transform (R 3x3, t (3,) metres). Points whose normalised radius² exceeds
    ``r2max`` are dropped (the distortion polynomial folds back far outside the image)."""
    P = np.zeros(_P_LEN)
    P[_FX], P[_FY], P[_CX], P[_CY], P[_SKEW] = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    d = np.zeros(14)
    d[: len(dist)] = dist
    P[_DIST : _DIST + 12] = d[:12]
    P[_TILT : _TILT + 9] = tilt_matrix(d[12], d[13]).ravel()
    P[_R2MAX] = r2max
    P[_HAS_DIST] = float(np.any(d != 0))
    P[_HAS_TILT] = float(np.any(d[12:] != 0))
    P[_R : _R + 9] = np.asarray(R, np.float64).ravel()
    P[_T : _T + 3] = np.asarray(t, np.float64).ravel()
    return P


@njit(cache=True, nogil=True, fastmath=_FAST)
def project_grid(g, rays, P, i0, i1):
    """Project every source pixel of rows [i0, i1) of grid ``g`` (a ``Grid``: reads
    ``depth``, h x w float32, NaN/<=0 unknown, and ``fill``, the stand-in depth of unknown
    pixels, used only to place them, for the hole / field-of-view mask; writes ``U``, ``V``,
    ``IZ``, h x w float32: u, v NaN where a point cannot be projected, iz = 0 where the pixel has
    no usable depth). rays: a ``Rays``, whose ``rx``, ``ry`` are the normalised source rays
    (x/z, y/z), h x w float32 each, or for a source without distortion, whose x/z depends on
    the column only and y/z on the row only, 1 x w and h x 1 (7 MB less to read at 1280x720).
    P: ``pack``. One branch-free loop per lens model, on 1-D rows, so LLVM vectorises it."""
    depth, fill, U, V, IZ = g.depth, g.fill, g.U, g.V, g.IZ
    c = P.copy()  # scalars below come from a private copy: no aliasing with the outputs
    row = np.empty(depth.shape[1], np.float32)  # a pinhole source's y/z, repeated along a row
    for i in range(i0, i1):
        rxi, ryi = _rays_of_row(rays, i, row)
        _project_row(depth[i], rxi, ryi, fill[i], c, U[i], V[i], IZ[i])


@njit(cache=True, inline="always")
def _rays_of_row(rays, i, row):
    """Source row i's x/z and y/z rays (1-D float32); a pinhole source's y/z, one value per
    row, repeated into ``row``."""
    rx, ry = rays.rx, rays.ry
    rxi = rx[min(i, rx.shape[0] - 1)]
    if ry.shape[1] == 1:
        row[:] = ry[i, 0]
        return rxi, row
    return rxi, ry[i]


@njit(cache=True, nogil=True, fastmath=_FAST)
def _project_row(d, rx, ry, fl, P, U, V, IZ):
    """One row of ``project_grid`` (1-D float32 arrays of one length)."""
    _project_span(d, rx, ry, fl, P, U, V, IZ, d.shape[0])


@njit(cache=True, nogil=True, fastmath=_FAST)
def _project_span(d, rx, ry, fl, P, U, V, IZ, n):
    """``_project_row`` on the first n entries of its rows (n <= their length). A count, not
    views: each view passed costs a reference count increment and decrement, and a short
    row's 8 views cost more than its pixels. The lens model picks one of four loops: each is
    branch-free, so LLVM vectorises it."""
    if P[_HAS_DIST] == 0.0:
        _row_loop(d, rx, ry, fl, P, U, V, IZ, False, False, False, n)
    elif P[_HAS_TILT] != 0.0:
        _row_loop(d, rx, ry, fl, P, U, V, IZ, True, True, True, n)
    elif P[_K4] != 0.0 or P[_K5] != 0.0 or P[_K6] != 0.0:  # the rational model
        _row_loop(d, rx, ry, fl, P, U, V, IZ, True, True, False, n)
    else:
        _row_loop(d, rx, ry, fl, P, U, V, IZ, True, False, False, n)


@njit(cache=True, inline="always", fastmath=_FAST)
def _row_loop(d, rx, ry, fl, P, U, V, IZ, distorted, rational, tilted, n):
    """The loop of ``_project_span``; the three flags are literals at each call, so every
    call compiles to its own loop without those branches."""
    r00, r01, r02 = P[_R], P[_R + 1], P[_R + 2]
    r10, r11, r12 = P[_R + 3], P[_R + 4], P[_R + 5]
    r20, r21, r22 = P[_R + 6], P[_R + 7], P[_R + 8]
    t0, t1, t2 = P[_T], P[_T + 1], P[_T + 2]
    fx, fy, cx, cy, sk = P[_FX], P[_FY], P[_CX], P[_CY], P[_SKEW]
    k1, k2, k3, k4, k5, k6 = P[_K1], P[_K2], P[_K3], P[_K4], P[_K5], P[_K6]
    p1, p2, s1, s2, s3, s4 = P[_P1], P[_P2], P[_S1], P[_S2], P[_S3], P[_S4]
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = P[_TILT : _TILT + 9]
    r2max = P[_R2MAX]
    nan = np.float32(np.nan)
    for j in range(n):
        z = d[j]
        known = z > 0.0  # False for NaN
        zz = z if known else fl[j]  # float32, and so are x and y (as they always were)
        x = rx[j] * zz
        y = ry[j] * zz
        X = r00 * x + r01 * y + r02 * zz + t0
        Y = r10 * x + r11 * y + r12 * zz + t1
        Z = r20 * x + r21 * y + r22 * zz + t2
        ok = Z > 1e-6
        iz = 1.0 / max(Z, 1e-6)
        a = X * iz
        b = Y * iz
        if distorted:
            r2 = a * a + b * b
            ok = ok & (r2 <= r2max)
            r4 = r2 * r2
            radial = 1.0 + k1 * r2 + k2 * r4 + k3 * r4 * r2
            if rational:
                radial = radial / (1.0 + k4 * r2 + k5 * r4 + k6 * r4 * r2)
            ab2 = 2.0 * a * b
            xd = a * radial + p1 * ab2 + p2 * (r2 + 2.0 * a * a) + s1 * r2 + s2 * r4
            yd = b * radial + p1 * (r2 + 2.0 * b * b) + p2 * ab2 + s3 * r2 + s4 * r4
            if tilted:
                tx = m0 * xd + m1 * yd + m2
                ty = m3 * xd + m4 * yd + m5
                tz = m6 * xd + m7 * yd + m8
                inv = 1.0 / tz if tz != 0.0 else 1.0
                xd = tx * inv
                yd = ty * inv
            a = xd
            b = yd
        U[j] = np.float32(fx * a + sk * b + cx) if ok else nan
        V[j] = np.float32(fy * b + cy) if ok else nan
        IZ[j] = np.float32(iz) if ok & known else np.float32(0.0)


@njit(cache=True, nogil=True)
def known_mean(depth):
    """Mean of the known (> 0) values of a depth map, or 1.0 when there are none."""
    s = 0.0
    n = 0
    for v in depth.ravel():
        if v > 0:
            s += v
            n += 1
    return np.float32(s / n) if n else np.float32(1.0)


@njit(cache=True, nogil=True)
def place_rows(g, rays, P, fallback, i0, i1):
    """Rows [i0, i1) of grid ``g``, one row at a time while it is in the cache: the stand-in
    depths (``row_fill``, ``fallback`` for an empty row), the projection (``project_grid``) and
    the row span (``row_span``, into ``g.lo`` and ``g.hi``). The same results as those three
    kernels one after the other (each part keeps its own loop, ``_project_row`` its fastmath
    flags), in one pass over the rows instead of three."""
    depth, fill, U, V, IZ = g.depth, g.fill, g.U, g.V, g.IZ
    c = P.copy()  # scalars below come from a private copy: no aliasing with the outputs
    row = np.empty(depth.shape[1], np.float32)  # a pinhole source's y/z, repeated along a row
    kn = word_mask(depth.shape[1])
    for i in range(i0, i1):
        _fill_row(depth[i], fallback, fill[i], kn)
        rxi, ryi = _rays_of_row(rays, i, row)
        _project_row(depth[i], rxi, ryi, fill[i], c, U[i], V[i], IZ[i])
        g.lo[i], g.hi[i] = _span(V[i])


@njit(cache=True, nogil=True)
def row_fill(depth, fallback, out, i0, i1):
    """A stand-in for unknown pixels: the farther of the nearest known values to the left and
    to the right in the same row (the one there is at a row's ends), or ``fallback`` for an
    empty row. It only places holes (for the field-of-view polygon and the occlusion test of
    ``_raster_scalar.cell``) and never becomes output depth. The farther one because a RealSense
    hole beside a depth edge is the far surface that one imager could not see: the nearer
    surface then hides, from the RealSense, only what lies between its own last pixel and the
    hole. Writes rows [i0, i1) of out."""
    kn = word_mask(depth.shape[1])
    for i in range(i0, i1):
        _fill_row(depth[i], fallback, out[i], kn)


@njit(cache=True, inline="always")
def word_mask(n):
    """A zeroed uint8 mask of n entries padded to whole 8-byte words, so that a scan can view
    it as uint64 and skip 8 entries at a time (the padding stays 0): ``_fill_row``'s
    known-mask, and the border-pixel and active-cell masks of ``_raster``."""
    return np.zeros((n + 7) // 8 * 8, np.uint8)


@njit(cache=True, inline="always")
def _fill_row(d, fallback, o, kn):
    """One row of ``row_fill`` (kn: ``word_mask``). Each scan carries its last known value
    from pixel to pixel, a chain that costs about 2 cycles a pixel; so both scans go 8 pixels
    at a time through a known-mask (one branch-free loop first), and an all-known word is a
    copy, an all-unknown word a fill, without the chain. Only mixed words run pixel by pixel
    (the same selects as the plain scan, so the same values). 1.0 -> 0.7 ms at 1280x720 with
    75 % holes, 1.4 -> 0.6 ms on the real frame doubled (scratch timing, round 7)."""
    zero = np.float32(0.0)
    n = d.shape[0]
    for j in range(n):
        kn[j] = np.uint8(d[j] > zero)
    words = kn.view(np.uint64)
    nw = n // 8  # whole words; the rest of the row goes pixel by pixel
    all_on, none = np.uint64(0x0101010101010101), np.uint64(0)
    last = zero
    for k in range(nw):  # last known to the left
        wv, b = words[k], 8 * k
        if wv == all_on:
            for q in range(8):
                o[b + q] = d[b + q]
            last = d[b + 7]
        elif wv == none:
            for q in range(8):
                o[b + q] = last
        else:
            for q in range(8):
                z = d[b + q]
                last = z if z > zero else last
                o[b + q] = last
    for j in range(8 * nw, n):
        z = d[j]
        last = z if z > zero else last
        o[j] = last
    nxt = zero  # next known to the right; keep the farther
    for j in range(n - 1, 8 * nw - 1, -1):
        z = d[j]
        nxt = z if z > zero else nxt
        o[j] = max(o[j], nxt)
    for k in range(nw - 1, -1, -1):
        wv, b = words[k], 8 * k
        if wv == all_on:  # o is d there already
            nxt = d[b]
        elif wv == none:
            for q in range(8):
                o[b + q] = max(o[b + q], nxt)
        else:
            for q in range(7, -1, -1):
                z = d[b + q]
                nxt = z if z > zero else nxt
                o[b + q] = max(o[b + q], nxt)
    if last == zero:  # no known pixel in this row
        for j in range(n):
            o[j] = fallback


@njit(cache=True, nogil=True)
def row_span(V, lo, hi, i0, i1):
    """Rows [i0, i1): the smallest and largest target row each source row's placed pixels
    reach, into ``lo`` and ``hi`` (float64, +inf / -inf for a row with none)."""
    for i in range(i0, i1):
        lo[i], hi[i] = _span(V[i])


@njit(cache=True, inline="always")
def _span(row):
    """The smallest and largest non-NaN value of a float32 row (+inf, -inf: none)."""
    inf = np.float32(np.inf)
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
    return min(a0, a1, a2, a3), max(b0, b1, b2, b3)


light_caches(globals())  # cache loads without numba's registry refresh (see _jit)
