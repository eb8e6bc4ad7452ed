"""SLIC superpixels and per-superpixel depth filling (Steps 1, 3 and 4 of the paper's method).

Labels are H x W int32 arrays in 0..n-1. Depth samples are given as flat pixel indices into the
label map plus float32 metres. Every per-superpixel statistic is vectorised with ``np.bincount``
or one sort, so cost does not grow with the number of superpixels.
"""

from __future__ import annotations

import cv2
import numpy as np

_ALGOS = {"slic": cv2.ximgproc.SLIC, "slico": cv2.ximgproc.SLICO, "mslic": cv2.ximgproc.MSLIC}


def slic(
    bgr: np.ndarray,
    n_superpixels: int = 400,
    algorithm: str = "slico",
    iterations: int = 10,
    ruler: float = 10.0,
    scale: float = 1.0,
) -> tuple[np.ndarray, int]:
    """SLIC superpixels of an H x W x 3 uint8 BGR image (in CIE Lab, as SLIC intends).

    n_superpixels sets the region size, sqrt(H W / n). ``scale`` < 1 segments a reduced copy and
    enlarges the labels with nearest neighbour: SLIC's cost falls with the pixel count.
    Returns (labels H x W int32 in 0..n-1, n).
    """
    h, w = bgr.shape[:2]
    img = bgr
    if scale != 1.0:
        size = (max(8, round(w * scale)), max(8, round(h * scale)))
        img = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2Lab)
    sh, sw = lab.shape[:2]
    region = max(4, round(np.sqrt(sh * sw / max(1, n_superpixels))))
    sp = cv2.ximgproc.createSuperpixelSLIC(lab, _ALGOS[algorithm], region, float(ruler))
    sp.iterate(iterations)
    sp.enforceLabelConnectivity(25)
    labels = sp.getLabels()
    present = np.bincount(labels.ravel()) > 0  # compact to 0..n-1 without a sort
    labels = (np.cumsum(present) - 1).astype(np.int32)[labels]
    if labels.shape != (h, w):
        labels = cv2.resize(labels, (w, h), interpolation=cv2.INTER_NEAREST)
    return labels, int(present.sum())


def region_mean(labels: np.ndarray, n: int, idx: np.ndarray, z: np.ndarray):
    """Mean of the samples in each superpixel. idx: flat pixel indices, z: values.
    Returns (value (n,) float32, NaN where empty; count (n,) int)."""
    lab = labels.ravel()[idx]
    cnt = np.bincount(lab, minlength=n)
    s = np.bincount(lab, weights=z, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        val = (s / cnt).astype(np.float32)
    return val, cnt


def region_median(labels: np.ndarray, n: int, idx: np.ndarray, z: np.ndarray):
    """Median of the samples in each superpixel (lower median for even counts): one lexsort.
    Returns (value (n,) float32, NaN where empty; count (n,) int)."""
    lab = labels.ravel()[idx]
    cnt = np.bincount(lab, minlength=n)
    val = np.full(n, np.nan, np.float32)
    if len(z):
        order = np.lexsort((z, lab))
        start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        has = cnt > 0
        val[has] = z[order][start[has] + (cnt[has] - 1) // 2]
    return val, cnt


def region_planes(
    labels: np.ndarray, n: int, idx: np.ndarray, z: np.ndarray, min_samples: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane per superpixel in *inverse* depth (a 3-D plane is exactly linear in
    1/z over the image): 1/z = a x + b y + c, from superpixels with ``min_samples`` or more
    samples that are not collinear. Returns (coef (n, 3) float64, NaN rows where no plane;
    count (n,) int). Coordinates are centred per superpixel for conditioning."""
    h, w = labels.shape
    lab = labels.ravel()[idx]
    x = (idx % w).astype(np.float64)
    y = (idx // w).astype(np.float64)
    q = 1.0 / z.astype(np.float64)
    cnt = np.bincount(lab, minlength=n).astype(np.float64)
    safe = np.maximum(cnt, 1)
    mx = np.bincount(lab, x, n) / safe
    my = np.bincount(lab, y, n) / safe
    dx, dy = x - mx[lab], y - my[lab]

    def s(v):
        return np.bincount(lab, v, n)

    A = np.empty((n, 3, 3))
    A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = s(dx * dx), s(dx * dy), s(dx)
    A[:, 1, 1], A[:, 1, 2], A[:, 2, 2] = s(dy * dy), s(dy), cnt
    A[:, 1, 0], A[:, 2, 0], A[:, 2, 1] = A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]
    b = np.stack([s(dx * q), s(dy * q), s(q)], axis=1)
    coef = np.full((n, 3), np.nan)
    spread = np.minimum(A[:, 0, 0], A[:, 1, 1]) / safe
    det = np.linalg.det(A)
    ok = (cnt >= min_samples) & (spread > 1.0) & (np.abs(det) > 1e-6 * safe**3)
    if ok.any():
        sol = np.linalg.solve(A[ok], b[ok][:, :, None])[:, :, 0]
        # back to absolute pixel coordinates: c' = c - a mx - b my
        sol[:, 2] -= sol[:, 0] * mx[ok] + sol[:, 1] * my[ok]
        coef[ok] = sol
    return coef, cnt.astype(np.int64)


def eval_planes(labels: np.ndarray, coef: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Depth image from per-superpixel inverse-depth planes; NaN where a superpixel has none.
    Each plane's depth is clamped to [lo, hi] of its own samples (n,) so that a plane fitted to a
    few points cannot run off to absurd depths at the far side of its superpixel."""
    h, w = labels.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    c = coef.astype(np.float32)[labels]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = 1.0 / (c[..., 0] * xx + c[..., 1] * yy + c[..., 2])
    z = np.clip(z, lo[labels], hi[labels]).astype(np.float32)
    z[~(z > 0)] = np.nan
    return z


def region_range(labels: np.ndarray, n: int, idx: np.ndarray, z: np.ndarray):
    """(min (n,), max (n,)) of the samples in each superpixel, NaN where empty."""
    lab = labels.ravel()[idx]
    lo = np.full(n, np.inf, np.float32)
    hi = np.full(n, -np.inf, np.float32)
    np.minimum.at(lo, lab, z.astype(np.float32))
    np.maximum.at(hi, lab, z.astype(np.float32))
    lo[~np.isfinite(lo)] = np.nan
    hi[~np.isfinite(hi)] = np.nan
    return lo, hi


def mean_colours(labels: np.ndarray, n: int, bgr: np.ndarray) -> np.ndarray:
    """Mean CIE Lab colour of each superpixel, (n, 3) float32."""
    lab = cv2.cvtColor(bgr, cv2.COLOR_BGR2Lab).reshape(-1, 3).astype(np.float64)
    flat = labels.ravel()
    cnt = np.maximum(np.bincount(flat, minlength=n), 1)
    return np.stack([np.bincount(flat, lab[:, c], n) / cnt for c in range(3)], 1).astype(np.float32)


def adjacency(labels: np.ndarray) -> np.ndarray:
    """Unique pairs (a, b), a != b, of 4-connected neighbouring superpixels, (m, 2) int64, both
    orders present."""
    pairs = [
        np.stack([labels[:, :-1].ravel(), labels[:, 1:].ravel()], 1),
        np.stack([labels[:-1, :].ravel(), labels[1:, :].ravel()], 1),
    ]
    p = np.concatenate(pairs)
    p = p[p[:, 0] != p[:, 1]].astype(np.int64)
    p = np.concatenate([p, p[:, ::-1]])
    n = int(labels.max()) + 1
    key = np.unique(p[:, 0] * n + p[:, 1])
    return np.stack([key // n, key % n], 1)


def fill_from_neighbours(
    values: np.ndarray, colours: np.ndarray, adj: np.ndarray, max_dist: float, rounds: int = 3
):
    """Give each empty superpixel (NaN in ``values``, shape (n,) or (n, k)) the value of its most
    similar-coloured filled neighbour when their Lab distance is below ``max_dist``; repeat
    ``rounds`` times so fills can spread. Returns (new values, filled mask (n,) bool)."""
    vals = values.copy()
    empty0 = np.isnan(vals if vals.ndim == 1 else vals[:, 0])
    filled = np.zeros(len(vals), bool)
    d = np.linalg.norm(colours[adj[:, 0]] - colours[adj[:, 1]], axis=1)
    for _ in range(rounds):
        has = ~np.isnan(vals if vals.ndim == 1 else vals[:, 0])
        cand = ~has[adj[:, 0]] & has[adj[:, 1]] & (d < max_dist)
        if not cand.any():
            break
        a, b, dd = adj[cand, 0], adj[cand, 1], d[cand]
        order = np.lexsort((dd, a))
        a, b = a[order], b[order]
        first = np.concatenate([[True], a[1:] != a[:-1]])
        vals[a[first]] = vals[b[first]]
        filled[a[first]] = True
    return vals, filled & empty0
