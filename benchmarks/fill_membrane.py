"""rigkit's ``--fill`` before issue 18 (the former ``rigkit.densify``), kept as a peer for
benchmarks/fill.py: edge-aware, reach-capped membrane hole filling guided by the mono image.

``fill_holes`` fills unknown depth from the known depth around it by edge-aware membrane
(harmonic) interpolation of 1/z, solved as one sparse linear system (SciPy): 1/z is affine in the
image for a plane, so holes in planes are filled exactly, slopes included (a smoothing filter
such as ``cv2.ximgproc``'s fast global smoother averages instead, and pulls a hole on a slanted
floor towards its nearer side: 9 % median error in our scene, against under 1 % here). The
neighbour weights fall across colour edges of the mono image, so a hole takes its depth from the
side that looks like it. Filling stops ``reach`` pixels from the
nearest known pixel, and only the support codes asked for are filled (by default RealSense holes
and occlusions, never pixels outside the RealSense's view). Large images are filled at a reduced
working resolution (``work_pixels``); known pixels always keep their value.
"""

from __future__ import annotations

import cv2
import numpy as np

from rigkit.fit.base import Support

DEFAULT_FILL_CODES = (Support.UNKNOWN, Support.OCCLUDED)
_FAR_WINDOW = 15  # pixels: how far around an occluded pixel to look for the occluded surface
_MIN_WEIGHT = 1e-3  # a colour edge cuts a neighbour's weight by at most this factor
_PULL = 1e-6  # weight of the prior that keeps pieces cut off from known pixels well posed


def fill_holes(
    depth: np.ndarray,
    guide: np.ndarray,
    support: np.ndarray | None = None,
    reach: float = 24.0,
    sigma_color: float = 16.0,
    fill_codes=DEFAULT_FILL_CODES,
    work_pixels: int = 1_500_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Fill unknown pixels of ``depth`` edge-aware, at most ``reach`` pixels from known ones.

    depth: H x W float32 metres, NaN unknown. guide: H x W x 3 uint8 BGR (or H x W grey) image
    of the same camera. support: H x W uint8 ``Support`` codes, or None (then known pixels count
    as OBSERVED and unknown ones as UNKNOWN). reach: largest distance (pixels) from a known pixel
    that may be filled. sigma_color: colour difference (grey levels) at which a neighbour's
    weight drops to 0.6; smaller keeps depth from crossing weaker colour edges.
    fill_codes: the support codes that may be filled. work_pixels: images larger than this are
    filled at a reduced resolution (the estimate is upsampled; known pixels are never changed).
    Returns (depth H x W float32 metres, support H x W uint8 with filled pixels set to FILLED);
    both are new arrays.
    """
    # the benchmark's frames are valid: the input checks live in rigkit.densify
    known = depth > 0  # False for NaN
    if support is None:
        support = np.where(known, Support.OBSERVED, Support.UNKNOWN).astype(np.uint8)
    out_depth, out_support = depth.copy(), support.astype(np.uint8, copy=True)
    wanted = ~known & np.isin(support, [int(c) for c in fill_codes])
    if not known.any() or not wanted.any():
        return out_depth, out_support
    # only pixels within reach of a known pixel
    dist = cv2.distanceTransform((~known).astype(np.uint8), cv2.DIST_L2, 3)
    wanted &= dist <= reach
    if not wanted.any():
        return out_depth, out_support
    behind = wanted & (support == Support.OCCLUDED)
    est = _membrane_fill(depth, known, wanted, guide, sigma_color, work_pixels, behind)
    take = wanted & np.isfinite(est)
    out_depth[take] = est[take]
    out_support[take] = Support.FILLED
    return out_depth, out_support


def _membrane_fill(depth, known, wanted, guide, sigma_color, work_pixels, behind) -> np.ndarray:
    """Edge-aware membrane interpolation of 1/z over ``wanted``; H x W float32 metres (NaN
    elsewhere). Large images are solved at a reduced resolution and upsampled."""
    h, w = depth.shape
    inv = np.where(known, 1.0 / np.where(known, depth, 1.0), 0.0).astype(np.float32)
    scale = min(1.0, float(np.sqrt(work_pixels / (h * w))))
    if scale >= 1.0:
        est = _membrane(inv, known, wanted, guide, sigma_color, behind)
    else:
        size = (max(2, round(w * scale)), max(2, round(h * scale)))
        share = cv2.resize(known.astype(np.float32), size, interpolation=cv2.INTER_AREA)
        small_inv = cv2.resize(inv, size, interpolation=cv2.INTER_AREA)
        small_known = share > 0.999
        small_inv = np.where(small_known, small_inv / np.maximum(share, 1e-6), 0).astype(np.float32)
        small_wanted = _any(wanted, size)
        small_wanted &= ~small_known
        small_guide = cv2.resize(guide, size, interpolation=cv2.INTER_AREA)
        small_behind = None
        if behind is not None:
            small_behind = _any(behind, size)
        small = _membrane(
            small_inv, small_known, small_wanted, small_guide, sigma_color, small_behind
        )
        small = np.where(small_known, small_inv, small)
        est = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (1.0 / est).astype(np.float32)
    z[~wanted | ~(est > 0) | ~np.isfinite(z)] = np.nan
    return z


def _membrane(inv, known, wanted, guide, sigma_color, behind=None, ratio=1.05) -> np.ndarray:
    """Solve, for the wanted pixels, sum_q w_pq (u_p - u_q) = 0 over their 4-neighbours q,
    with known pixels fixed: a harmonic fill, exact for 1/z of a plane, whose weights
    ``exp(-|I_p - I_q|^2 / (2 sigma^2))`` fall across colour edges. A tiny pull towards the
    neighbourhood mean keeps pieces cut off from every known pixel well posed.

    behind: H x W bool, pixels known to lie behind an occluding edge (OCCLUDED): they take
    boundary values only from the far side (``_far_side``), never from the occluder."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    h, w = inv.shape
    n = int(wanted.sum())
    out = np.full((h, w), np.nan, np.float32)
    if n == 0:
        return out
    idx = np.full((h, w), -1, np.int64)
    idx[wanted] = np.arange(n)
    g = guide.astype(np.float32)
    rows, cols, vals = [], [], []
    diag = np.full(n, _PULL, np.float64)
    rhs = np.zeros(n, np.float64)
    mean = _local_mean(inv, known)
    rhs += _PULL * mean[wanted]
    edges = []
    flat_idx = np.arange(h * w).reshape(h, w)
    for dy, dx in ((0, 1), (1, 0)):
        a = (slice(0, h - dy), slice(0, w - dx))
        b = (slice(dy, h), slice(dx, w))
        wgt = np.exp(-np.sum((g[a] - g[b]) ** 2, axis=2) / (2 * sigma_color**2))
        wgt = np.maximum(wgt, _MIN_WEIGHT)  # keeps the system well conditioned for the solver
        for p, q in ((a, b), (b, a)):
            pw = wanted[p]
            flat = flat_idx[p][pw]
            edges.append(
                (idx[p][pw], wgt[pw], wanted[q][pw], idx[q][pw], known[q][pw], inv[q][pw], flat)
            )
    far_only = _far_side(inv, known, behind)
    for ip, wq, q_wanted, iq, q_known, q_inv, flat in edges:
        fixed = q_known & far_only(flat, q_inv)
        np.add.at(diag, ip, np.where(q_wanted | fixed, wq, 0.0))
        rows.append(ip[q_wanted])
        cols.append(iq[q_wanted])
        vals.append(-wq[q_wanted])
        np.add.at(rhs, ip[fixed], wq[fixed] * q_inv[fixed])
    rows.append(np.arange(n))
    cols.append(np.arange(n))
    vals.append(diag)
    A = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()
    out[wanted] = spsolve(A, rhs).astype(np.float32)
    return out


def _far_side(inv, known, behind, k: int = _FAR_WINDOW, ratio: float = 1.05):
    """A test ``far_only(p_flat, q_inv)`` for boundary edges: True unless the wanted pixel lies
    behind an occluder and its known neighbour is nearer (by more than ``ratio``) than the
    farthest known pixel in the k x k window around it, the occluded surface's side."""
    if behind is None or not behind.any():
        return lambda p_flat, q_inv: np.ones(p_flat.shape, bool)
    far = cv2.erode(np.where(known, inv, np.inf).astype(np.float32), np.ones((k, k), np.uint8))
    far, beh = far.ravel(), behind.ravel()
    return lambda p_flat, q_inv: ~beh[p_flat] | (q_inv <= far[p_flat] * ratio)


def _local_mean(inv, known, k: int = 15) -> np.ndarray:
    """Mean of the known 1/z in a k x k box (0 where none): the weak prior of ``_membrane``."""
    num = cv2.boxFilter(inv, -1, (k, k), normalize=False)
    den = cv2.boxFilter(known.astype(np.float32), -1, (k, k), normalize=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        fallback = float(inv[known].mean()) if known.any() else 0.0
        return np.where(den > 0, num / den, fallback).astype(np.float32)


def _any(mask: np.ndarray, size) -> np.ndarray:
    """Downsample a bool mask to ``size`` (w, h): True where any covered pixel is True."""
    return cv2.resize(mask.astype(np.float32), size, interpolation=cv2.INTER_AREA) > 0
