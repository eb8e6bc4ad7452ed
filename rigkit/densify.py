"""Hole filling guided by the mono image, with a background prior (shared by the fit methods).

``fill_holes`` fills unknown depth by a normalized convolution with OpenCV's guided filter (the
grey mono image as the guide): ``GF(depth * w) / GF(w)`` on the hole pixels, known pixels kept
as measured. What it adds to that plain five-line filter is a **background prior**: a hole
beside a depth edge belongs to the far side (an occlusion shadow, or the RealSense's own hole on
the far side of an edge). A hole pixel's background is the farther of the nearest known depths
left and right of it in its row (the baseline runs along the rows, so a shadow lies between its
occluder and the surface behind it), and the source weight ``w`` drops every known pixel more
than ``jump`` nearer than the background of a hole pixel within the filter's reach. The
occluder then never feeds its shadow, however the colours look; the surface behind does, with
the guide's edges. Elsewhere every known pixel counts, as in the plain filter.

Hole pixels with no source within the filter's reach (2 radii) are filled from coarser levels
(box filters on half, quarter, ... size), as many as ``reach`` needs. Pixels with no far-side
source even there take their row background when they are OCCLUDED (they lie behind a nearer
surface), else the nearest known depth (a hole on the near surface, away from its edge).
Only the support codes asked for are filled (by default RealSense holes and occlusions, never
pixels outside the RealSense's view), filled pixels are marked FILLED, and nothing farther than
``reach`` from known depth is filled. Measured in benchmarks/fill.py (docs/reproject.md, "Fill").
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from numba import njit

from . import _check
from ._simd import prefer_wide_vectors
from .errors import InputError
from .support import Support

prefer_wide_vectors()  # before this module's kernels compile or load (rigkit/_simd.py)

DEFAULT_FILL_CODES = (Support.UNKNOWN, Support.OCCLUDED)
MIN_WEIGHT = 0.01  # a pixel whose filtered source weight is below this has no source in reach


class Sources(NamedTuple):
    """What ``fill_holes`` filtered, H x W float32 each, for fills built on it
    (``rigkit.densify_auto``): ``background`` (``row_background``), ``src`` and ``zsrc``
    (``far_side``) and ``den``, the guided filter of ``src`` (a pixel with ``den`` below
    ``MIN_WEIGHT`` has no source in the guided filter's reach)."""

    background: np.ndarray
    src: np.ndarray
    zsrc: np.ndarray
    den: np.ndarray


def fill_holes(
    depth: np.ndarray,
    guide: np.ndarray,
    support: np.ndarray | None = None,
    reach: float = 24.0,
    sigma_color: float = 16.0,
    fill_codes=DEFAULT_FILL_CODES,
    radius: int = 8,
    jump: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Fill unknown pixels of ``depth``, at most ``reach`` pixels from known ones.

    depth: H x W float32 metres, NaN unknown. guide: H x W x 3 uint8 BGR (or H x W grey) image
    of the same camera. support: H x W uint8 ``Support`` codes, or None (then known pixels count
    as OBSERVED and unknown ones as UNKNOWN). reach: largest distance (pixels) from a known pixel
    that may be filled. sigma_color: grey-level contrast the guided filter treats as an edge
    (its regularisation is ``sigma_color**2``; the plain baseline's 1e-3 * 255**2 is about
    8**2, and 8 and 16 score alike). fill_codes: the support codes that may be filled.
    radius: guided-filter radius (pixels). jump: relative depth step below a hole's background
    that makes a known pixel the occluder's side (10 %). Returns (depth H x W float32 metres,
    support H x W uint8 with filled pixels set to FILLED); both are new arrays.
    """
    out_depth, out_support, _ = fill_holes_sources(
        depth, guide, support, reach, sigma_color, fill_codes, radius, jump
    )
    return out_depth, out_support


def fill_holes_sources(
    depth, guide, support=None, reach=24.0, sigma_color=16.0, fill_codes=DEFAULT_FILL_CODES,
    radius=8, jump=0.1,
) -> tuple[np.ndarray, np.ndarray, Sources | None]:  # fmt: skip
    """``fill_holes`` (the same arguments and checks), and the ``Sources`` it filtered, so a
    fill built on them does not compute them again; None when nothing was to be filled or
    nothing is known (then no pixel was filled)."""
    if not isinstance(guide, np.ndarray) or guide.ndim != 2:
        guide = _check.bgr(guide, "guide")
    elif guide.dtype != np.uint8:
        raise InputError(f"guide must be uint8, got {guide.dtype}")
    depth = _check.depth(depth, "depth")
    h, w = depth.shape
    if guide.shape[:2] != (h, w):
        raise InputError(
            f"guide is {guide.shape[1]}x{guide.shape[0]} but depth is {w}x{h}; "
            "they must show the same camera"
        )
    known = depth > 0  # False for NaN
    if support is None:
        support = np.where(known, Support.OBSERVED, Support.UNKNOWN).astype(np.uint8)
    elif support.shape != (h, w):
        raise InputError(f"support has shape {support.shape} but depth has shape {(h, w)}")
    if not reach > 0:
        raise InputError(f"reach must be a positive number of pixels, got {reach!r}")
    if not (isinstance(radius, int | np.integer) and radius >= 1):
        raise InputError(f"radius must be a whole number of pixels >= 1, got {radius!r}")
    if not sigma_color > 0:
        raise InputError(f"sigma_color must be a positive grey level, got {sigma_color!r}")
    if not 0 < jump < 1:
        raise InputError(f"jump must be a share between 0 and 1, got {jump!r}")
    lut = np.zeros(256, np.uint8)
    lut[[int(c) for c in fill_codes]] = 1
    # one pass for what the numpy version took six temporaries and a fancy index to find
    z, unknown, background, wanted, n_known = _prepare(depth, support.astype(np.uint8), lut)
    if wanted == 0 or n_known == 0:
        return depth.copy(), support.astype(np.uint8, copy=True), None
    # only pixels within reach of a known pixel
    dist = cv2.distanceTransform(unknown, cv2.DIST_L2, 3)
    grey = guide if guide.ndim == 2 else cv2.cvtColor(guide, cv2.COLOR_BGR2GRAY)
    # level l reaches 2 r 2**l pixels from its sources: as many levels below as ``reach`` needs
    levels = max(0, int(np.ceil(np.log2(max(1.0, reach / (2 * radius))))))
    src, zsrc = far_side(z, radius, jump, background)
    gf = cv2.ximgproc.createGuidedFilter(grey, radius, float(sigma_color) ** 2)
    den, num = gf.filter(src), gf.filter(zsrc)
    out_depth, out_support, rest = _combine(
        depth,
        support.astype(np.uint8),
        unknown,
        lut,
        dist,
        np.float32(reach),
        den,
        num,
        np.uint8(Support.FILLED),
    )
    sources = Sources(background, src, zsrc, den)
    if rest.size == 0:
        return out_depth, out_support, sources
    est = np.zeros(rest.size, np.float32)
    if levels > 0 and min(z.shape) >= 4 * radius:
        est = _below(zsrc, src, rest, radius, jump, levels)
    left = ~(est > 0)
    if left.any():
        # no far-side source in reach: an occluded pixel lies behind a nearer surface, so it
        # takes its row background; any other (a hole on the near surface, away from its edge)
        # the nearest known depth
        at = rest[left]
        back = background.ravel()[at]
        behind = (out_support.ravel()[at] == Support.OCCLUDED) & (back > 0)
        fill = back.copy()
        if not behind.all():
            fill[~behind] = _nearest_known(z, unknown == 0, at[~behind])
        est[left] = fill
    got = est > 0
    out_depth.ravel()[rest[got]] = est[got]
    out_support.ravel()[rest[got]] = Support.FILLED
    return out_depth, out_support, sources


@njit(cache=True, nogil=True)
def _prepare(depth, support, lut):
    """One pass over H x W ``depth`` (float32 metres, NaN unknown) and ``support`` (uint8):
    z (float32, 0 unknown), unknown (uint8 1/0, for the distance transform), the row background
    of each hole pixel (``row_background``), how many unknown pixels have a code in ``lut``
    (uint8 1 for the codes to fill), and how many pixels are known."""
    h, w = depth.shape
    z = np.empty((h, w), np.float32)
    unknown = np.empty((h, w), np.uint8)
    background = np.zeros((h, w), np.float32)
    wanted = 0
    n_known = 0
    for y in range(h):
        for x in range(w):
            v = depth[y, x]
            if v > 0:  # False for NaN
                z[y, x] = v
                unknown[y, x] = 0
                n_known += 1
            else:
                z[y, x] = 0
                unknown[y, x] = 1
                wanted += lut[support[y, x]]
        _row_sweeps(z, background, y)  # the row is still in cache
    return z, unknown, background, wanted, n_known


@njit(cache=True, nogil=True)
def _combine(depth, support, unknown, lut, dist, reach, den, num, filled):
    """The filled copies of ``depth`` and ``support``: each unknown pixel with a code in ``lut``
    within ``reach`` of known depth takes ``num / den`` (and the code ``filled``) where the
    source weight ``den`` is at least ``MIN_WEIGHT``. Returns (depth, support, the flat
    indices of the wanted pixels that got nothing: int64)."""
    h, w = depth.shape
    out = depth.copy()
    codes = support.copy()
    rest = np.empty(h * w, np.int64)
    n = 0
    min_weight = np.float32(MIN_WEIGHT)
    for y in range(h):
        for x in range(w):
            if unknown[y, x] and lut[support[y, x]] and dist[y, x] <= reach:
                d = den[y, x]
                e = np.float32(num[y, x] / d) if d > min_weight else np.float32(0)
                if e > 0:
                    out[y, x] = e
                    codes[y, x] = filled
                else:
                    rest[n] = y * w + x
                    n += 1
    return out, codes, rest[:n].copy()


def fill_nearest(
    depth: np.ndarray, support: np.ndarray, fill_codes=DEFAULT_FILL_CODES
) -> tuple[np.ndarray, np.ndarray]:
    """Give every unknown pixel whose support code is in ``fill_codes`` the depth of the nearest
    known pixel (found on the half-size grid, as ``fill_holes`` does beyond its levels), marked
    FILLED: what ``fill_holes`` leaves beyond its ``reach``, for a complete map.

    depth: H x W float32 metres, NaN unknown. support: H x W uint8 ``Support`` codes.
    Returns (depth, support): new arrays (the inputs unchanged when nothing is known or wanted).
    """
    depth = _check.depth(depth, "depth")
    support = np.asarray(support)
    if support.shape != depth.shape:
        raise InputError(f"support has shape {support.shape} but depth has shape {depth.shape}")
    known = depth > 0  # False for NaN
    lut = np.zeros(256, bool)
    lut[[int(c) for c in fill_codes]] = True
    want = ~known & lut[support.astype(np.uint8)]
    out_d, out_s = depth.copy(), support.astype(np.uint8, copy=True)
    if not want.any() or not known.any():
        return out_d, out_s
    idx = np.flatnonzero(want)
    out_d.ravel()[idx] = _nearest_known(np.where(known, depth, 0).astype(np.float32), known, idx)
    out_s.ravel()[idx] = Support.FILLED
    return out_d, out_s


def _nearest_known(z, known, idx) -> np.ndarray:
    """The depth of the nearest known pixel for each flat index, found on the half-size grid
    (each cell the mean of its known pixels): float32 metres per index."""
    h, w = z.shape
    size = ((w + 1) // 2, (h + 1) // 2)
    share = cv2.resize(
        known.view(np.uint8).astype(np.float32), size, interpolation=cv2.INTER_LINEAR
    )
    zh = cv2.resize(z, size, interpolation=cv2.INTER_LINEAR)
    filled = share > 0
    _, label = cv2.distanceTransformWithLabels(
        np.uint8(1) - filled.view(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
    )
    y, x = np.divmod(idx, w)
    # DIST_LABEL_PIXEL numbers the known cells 1, 2, ... in raster order
    cell = np.flatnonzero(filled.ravel())[label.ravel()[(y // 2) * size[0] + x // 2] - 1]
    return (zh.ravel()[cell] / share.ravel()[cell]).astype(np.float32)


def _fill_level(z, grey, idx, r, eps, jump, levels: int, background=None) -> np.ndarray:
    """Normalized convolution of ``z`` (H x W float32 metres, 0 unknown) at the flat pixel
    indices ``idx``, its sources the far-side pixels (``far_side``, ``jump``):
    the guided filter on the full-size level (``grey`` given), a box filter on the levels
    below. Returns float32 metres per index, 0 where no source was in reach even ``levels``
    levels below (each half the size of the one above). background: ``row_background(z)``
    when the caller has it."""
    src, zsrc = far_side(z, r, jump, background)
    if grey is not None:
        gf = cv2.ximgproc.createGuidedFilter(grey, r, eps)
        den, num = gf.filter(src), gf.filter(zsrc)
    else:  # the levels below: few pixels, far from their sources, where the guide adds little
        den = cv2.boxFilter(src, -1, (2 * r + 1, 2 * r + 1))
        num = cv2.boxFilter(zsrc, -1, (2 * r + 1, 2 * r + 1))
    d, n = den.ravel()[idx], num.ravel()[idx]
    est = np.zeros(idx.size, np.float32)
    np.divide(n, d, out=est, where=d > MIN_WEIGHT)
    rest = ~(est > 0)
    if levels > 0 and min(z.shape) >= 4 * r and rest.any():
        est[rest] = _below(zsrc, src, idx[rest], r, jump, levels)
    return est


def _below(zsrc, src, idx, r, jump, levels: int) -> np.ndarray:
    """``_fill_level`` one level down (half the size) for the flat indices ``idx``: the level
    gets the area mean of the sources ``zsrc / src``, so left-out pixels stay out."""
    h, w = zsrc.shape
    size = ((w + 1) // 2, (h + 1) // 2)
    zs = cv2.resize(zsrc, size, interpolation=cv2.INTER_LINEAR)
    ws = cv2.resize(src, size, interpolation=cv2.INTER_LINEAR)
    zs = np.divide(zs, ws, out=np.zeros_like(zs), where=ws > 0.5)
    y, x = np.divmod(idx, w)
    cells, back = np.unique((y // 2) * size[0] + x // 2, return_inverse=True)
    return _fill_level(zs, None, cells, r, 0.0, jump, levels - 1)[back]


def far_side(z, r, jump, background=None) -> tuple[np.ndarray, np.ndarray]:
    """(w, z * w), H x W float32: the source weight w is 1 for known pixels (z > 0) that are not
    the near side of a hole, else 0. A hole pixel's background is the farther of the nearest
    known depths left and right of it in its row (``row_background``: the baseline runs along
    the rows, so an occlusion shadow lies between its occluder and the surface behind); a known
    pixel more than ``jump`` nearer than the background of a hole pixel within the filter's
    reach (2 r) is the occluder's side, and feeds no hole."""
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (4 * r + 1, 4 * r + 1))
    far = cv2.dilate(row_background(z) if background is None else background, k)
    return _sources(z, far, np.float32(1 - jump))


@njit(cache=True, nogil=True)
def _sources(z, far, keep):
    """(w, z * w) for the known pixels no nearer than ``keep`` times ``far`` (one pass)."""
    h, w = z.shape
    src = np.empty((h, w), np.float32)
    zsrc = np.empty((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            v = z[y, x]
            ok = v > 0 and v >= far[y, x] * keep
            src[y, x] = np.float32(1) if ok else np.float32(0)
            zsrc[y, x] = v if ok else np.float32(0)
    return src, zsrc


@njit(cache=True, nogil=True)
def row_background(z):
    """H x W float32: for each hole pixel (z == 0) the farther of the nearest known depths to
    its left and right in its row (the one side where the other is open), 0 elsewhere."""
    out = np.zeros(z.shape, np.float32)
    for y in range(z.shape[0]):
        _row_sweeps(z, out, y)
    return out


@njit(cache=True, nogil=True)
def _row_sweeps(z, out, y):
    """Row ``y`` of ``row_background``: a sweep from the left, then one from the right."""
    w = z.shape[1]
    last = np.float32(0)
    for x in range(w):
        v = z[y, x]
        if v > 0:
            last = v
        else:
            out[y, x] = last
    last = np.float32(0)
    for x in range(w - 1, -1, -1):
        v = z[y, x]
        if v > 0:
            last = v
        elif last > out[y, x]:
            out[y, x] = last
