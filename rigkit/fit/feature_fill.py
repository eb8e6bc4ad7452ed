"""Hole filling for the ``feature`` method: per-superpixel fills of sparse or carried depth,
crack filling after a forward warp, the background-side fill along the baseline, denoising.

All work on H x W float32 metres with NaN unknown, at the working size.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import RigkitError
from . import _superpixel as sp


def fill_superpixels(labels, n, idx, z, small, c) -> np.ndarray:
    """Working-size depth with each superpixel given the mean/median/plane of its samples
    (flat indices ``idx``, metres ``z``), empty ones optionally from similar neighbours."""
    agg = c["aggregate"]
    if agg == "mean":
        val, _ = sp.region_mean(labels, n, idx, z)
    elif agg in ("median", "plane"):
        val, _ = sp.region_median(labels, n, idx, z)
    else:
        raise RigkitError(f"unknown aggregate {agg!r}; choose mean, median or plane")
    if c["fill_colour"] and np.isnan(val).any():
        # every other row and column: the same colour statistics for a quarter of the cost
        lab2 = np.ascontiguousarray(labels[::2, ::2])
        cols = sp.mean_colours(lab2, n, np.ascontiguousarray(small[::2, ::2]))
        val, _ = sp.fill_from_neighbours(val, cols, sp.adjacency(lab2), c["fill_colour"])
    out = val[labels]
    if agg == "plane":
        coef, _ = sp.region_planes(labels, n, idx, z)
        lo, hi = sp.region_range(labels, n, idx, z)
        pl = sp.eval_planes(labels, coef, lo, hi)
        out = np.where(np.isfinite(pl), pl, out)
    return out.astype(np.float32)


def fill_cracks(depth: np.ndarray, max_jump: float = 0.03) -> np.ndarray:
    """Fill the one-pixel cracks a forward warp leaves: an unknown pixel with 4+ known
    neighbours in 3 x 3 that agree within ``max_jump`` (relative) gets their mean. Depth edges
    are left alone, so nothing is invented across them."""
    known = np.isfinite(depth)
    z0 = np.where(known, depth, 0).astype(np.float32)
    k = np.ones((3, 3), np.uint8)
    cnt = cv2.boxFilter(known.astype(np.float32), -1, (3, 3), normalize=False)
    s = cv2.boxFilter(z0, -1, (3, 3), normalize=False)
    hi = cv2.dilate(z0, k)
    lo = cv2.erode(np.where(known, depth, np.inf).astype(np.float32), k)
    with np.errstate(over="ignore"):
        fill = ~known & (cnt >= 4) & (hi <= lo * (1 + max_jump))
    out = depth.copy()
    out[fill] = s[fill] / cnt[fill]
    return out


def nearest_in_superpixel(dense, labels, fallback) -> np.ndarray:
    """Each unknown pixel of ``dense`` takes the depth of the nearest known pixel when that one
    lies in the same superpixel (a surface continues up to its outline), else ``fallback``."""
    known = np.isfinite(dense)
    if not known.any():
        return fallback
    src = np.where(known, 0, 255).astype(np.uint8)
    _, lab = cv2.distanceTransformWithLabels(src, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    # DIST_LABEL_PIXEL numbers the zero pixels 1, 2, ... in raster order
    near = np.flatnonzero(known.ravel())[lab.ravel() - 1]
    same = labels.ravel()[near] == labels.ravel()
    out = np.where(same, dense.ravel()[near], fallback.ravel())
    return out.reshape(dense.shape).astype(np.float32)


def background_fill(dense, fallback, along_x: bool, max_gap: float) -> np.ndarray:
    """Fill each unknown pixel with the farther of the nearest known depths on either side of it
    along the baseline direction (rows when ``along_x``, else columns): holes beside a depth
    edge (occlusions, and the RealSense's own edge holes) belong to the background. Gaps wider
    than ``max_gap`` of the image, or open on one side, take ``fallback``."""
    d = dense if along_x else dense.T
    fb = fallback if along_x else fallback.T
    h, w = d.shape
    known = np.isfinite(d)
    col = np.broadcast_to(np.arange(w, dtype=np.int32), (h, w))
    left = np.maximum.accumulate(np.where(known, col, np.int32(-1)), axis=1)
    right = np.minimum.accumulate(np.where(known, col, np.int32(w))[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    ok = (left >= 0) & (right < w) & (right - left <= max(2, max_gap * w))
    zl = d[rows, np.clip(left, 0, w - 1)]
    zr = d[rows, np.clip(right, 0, w - 1)]
    out = np.where(known, d, np.where(ok, np.fmax(zl, zr), fb)).astype(np.float32)
    return out if along_x else np.ascontiguousarray(out.T)


def median_denoise(depth: np.ndarray, ksize: int) -> np.ndarray:
    """NaN-aware median filter (ksize 3 or 5): a known pixel takes the median of its window, the
    holes counting as 0, only where most of the window is known; holes stay holes."""
    known = np.isfinite(depth)
    z0 = np.where(known, depth, 0).astype(np.float32)
    med = cv2.medianBlur(z0, ksize)
    cnt = cv2.boxFilter(known.astype(np.float32), -1, (ksize, ksize), normalize=False)
    use = known & (cnt >= ksize * ksize - 1) & (med > 0)
    return np.where(use, med, depth).astype(np.float32)
