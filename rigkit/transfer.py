"""Calibration-free dense transfer: self-calibrate the rig from the feature matches.

Each match gives a mono pixel x = (u, v) and a RealSense pixel x' = (u', v') with its depth z'.
Whatever the two cameras' intrinsics and relative pose, the point X~ = (u' z', v' z', z', 1) is a
fixed linear function of the 3-D point in the RealSense frame, so the mono pixel is
x ~ P X~ for one 3 x 4 matrix P (a pinhole camera "resected" against the RealSense's 3-D points).
P is found from six or more matches by the DLT inside RANSAC, without any calibration. Then every
RealSense depth pixel, not just the matched ones, can be carried into the mono image with a
z-buffer, and the third row of P gives the depth in the mono camera's own frame.

The absolute depth scale is not observable from images alone; we fix it with the paper's own
assumption (the two cameras see the same depth), as the median ratio over the inlier matches.
A near-planar scene does not determine P; then ``resect`` returns None and the caller falls back.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class Resection:
    """P: 3 x 4 float64 mapping X~ = (u' z', v' z', z', 1) to mono pixels (homogeneous), scaled
    so that its third row gives the mono depth in metres. inliers: N bool. rms: inlier
    reprojection error in pixels."""

    P: np.ndarray
    inliers: np.ndarray
    rms: float


def _normaliser(pts: np.ndarray, per_axis: bool = False) -> np.ndarray:
    """Hartley normalisation: centre the points, mean distance sqrt(dim); ``per_axis`` scales
    each axis to unit spread instead (u' z' and z' differ by two orders of magnitude)."""
    d = pts.shape[1]
    c = pts.mean(0)
    if per_axis:
        s = 1.0 / np.maximum(pts.std(0), 1e-12)
    else:
        s = np.full(d, np.sqrt(d) / max(np.mean(np.linalg.norm(pts - c, axis=1)), 1e-12))
    T = np.eye(d + 1)
    T[:d, :d] = np.diag(s)
    T[:d, d] = -s * c
    return T


def _dlt_rows(X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The 2 N x 12 DLT system for homogeneous X (..., N, 4) and pixels x (..., N, 2)."""
    z = np.zeros_like(X)
    r1 = np.concatenate([X, z, -x[..., :1] * X], -1)
    r2 = np.concatenate([z, X, -x[..., 1:] * X], -1)
    return np.concatenate([r1, r2], -2)


def _errors(P: np.ndarray, X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Reprojection errors (..., N) of P (..., 3, 4); points behind the camera (the sign of the
    third coordinate disagreeing with the majority's) get infinity."""
    q = X @ np.swapaxes(P, -1, -2)
    sign = np.sign(np.sum(np.sign(q[..., 2]), axis=-1, keepdims=True))
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.linalg.norm(q[..., :2] / q[..., 2:3] - x, axis=-1)
    e[~(q[..., 2] * sign > 0) | ~np.isfinite(e)] = np.inf
    return e


def _refine(P, X, x, thr, min_n, rounds: int = 4):
    """Refit P by DLT on its inliers until they stop changing. Returns (P, MSAC cost, inlier
    mask) or (None, inf, None) when too few inliers remain."""
    inl = _errors(P, X, x) < thr
    for _ in range(rounds):
        if inl.sum() < min_n:
            return None, np.inf, None
        A = _dlt_rows(X[inl], x[inl])
        P = np.linalg.eigh(A.T @ A)[1][:, 0].reshape(3, 4)  # = the SVD's last right vector
        e = _errors(P, X, x)
        new = e < thr
        if np.array_equal(new, inl):
            break
        inl = new
    if inl.sum() < min_n:
        return None, np.inf, None
    return P, float(np.sum(np.minimum(e, thr) ** 2)), inl


def resect(*args, **kwargs) -> Resection | None:
    """Robustly fit P with x_mono ~ P (u' z', v' z', z', 1): the best of
    :func:`resect_candidates` (same arguments), or None."""
    cands = resect_candidates(*args, **kwargs)
    return cands[0] if cands else None


def resect_candidates(
    mono_pts: np.ndarray,
    rs_pts: np.ndarray,
    rs_z: np.ndarray,
    threshold_px: float = 2.0,
    iterations: int = 500,
    min_inliers: int = 12,
    seed: int = 0,
    lo_top: int = 5,
    batch: int = 100,
    min_iterations: int = 300,
) -> list[Resection]:
    """Fit P with x_mono ~ P (u' z', v' z', z', 1) by DLT inside LO-MSAC.

    mono_pts, rs_pts: N x 2 pixels; rs_z: N float32 metres (NaN allowed, ignored). Returns the
    locally optimised results of the ``lo_top`` best hypotheses, best MSAC cost first, without
    duplicates: when the matched depths span a narrow range, several of them fit the matches
    equally well yet carry the rest of the depth map differently, and the caller may choose
    with the whole image (``photo_cost``). Empty when there are too few inliers or the inlier
    3-D points are nearly coplanar (P is then not determined off their plane).
    """
    ok = np.isfinite(rs_z) & (rs_z > 0)
    x2 = mono_pts[ok].astype(np.float64)
    z = rs_z[ok].astype(np.float64)
    X3 = np.column_stack([rs_pts[ok, 0] * z, rs_pts[ok, 1] * z, z])
    n = len(z)
    if n < max(min_inliers, 6):
        return []
    T2, T3 = _normaliser(x2), _normaliser(X3, per_axis=True)
    xn = x2 * T2[0, 0] + T2[:2, 2]
    Xn = np.column_stack([X3 * np.diag(T3)[:3] + T3[:3, 3], np.ones(n)])
    thr = threshold_px * T2[0, 0]  # the threshold in normalised units
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, (3 * iterations, 6))  # minimal sets: six distinct matches
    srt = np.sort(idx, axis=1)
    idx = idx[np.all(srt[:, 1:] != srt[:, :-1], axis=1)][:iterations]
    # in batches, stopping once the best inlier share makes a clean sample 99.9% certain
    # (the adaptive count of classic RANSAC); MSAC cost ranks hypotheses better than a count
    Ps, costs, done = [], [], 0
    for start in range(0, len(idx), batch):
        sel = idx[start : start + batch]
        H = np.linalg.svd(_dlt_rows(Xn[sel], xn[sel]))[2][:, -1].reshape(len(sel), 3, 4)
        e = _errors(H, Xn, xn)
        Ps.append(H)
        costs.append(np.sum(np.minimum(e, thr) ** 2, axis=1))
        done += len(sel)
        share = np.max(np.sum(e < thr, axis=1)) / n
        clean = share**6  # chance that a sample of six is all inliers
        need = np.log(1e-3) / np.log1p(-clean) if 1e-9 < clean < 1 else (1 if clean else np.inf)
        if done >= max(need, min_iterations):
            break
    Ps, cost = np.concatenate(Ps), np.concatenate(costs)
    out, seen = [], []
    for h in np.argsort(cost)[:lo_top]:  # local optimisation of the best few
        P, c, inl = _refine(Ps[h], Xn, xn, thr, max(min_inliers, 6))
        if P is None:
            continue
        # coplanar inliers leave P undetermined off their plane
        ev = np.linalg.eigvalsh(np.cov(Xn[inl, :3].T))
        if ev[0] < 1e-3 * ev[-1]:
            continue
        Pn = P / np.linalg.norm(P) * np.sign(P[2, 2] or 1)
        if any(np.allclose(Pn, q, atol=1e-6) for q in seen):
            continue
        seen.append(Pn)
        e = _errors(P, Xn, xn)
        P = np.linalg.inv(T2) @ P @ T3
        w3 = np.column_stack([X3, np.ones(n)]) @ P[2]
        scale = np.median(w3[inl] / z[inl])  # fixes the sign too
        if not np.isfinite(scale) or scale == 0:
            continue
        inliers = np.zeros(len(rs_z), bool)
        inliers[np.flatnonzero(ok)[inl]] = True
        rms = float(np.sqrt(np.mean((e[inl] / T2[0, 0]) ** 2)))
        out.append((c, Resection(P / scale, inliers, rms)))
    return [r for _, r in sorted(out, key=lambda cr: cr[0])]


def photo_cost(
    P: np.ndarray, rs_depth: np.ndarray, rs_grey: np.ndarray, mono_grey: np.ndarray, step: int = 2
) -> float:
    """How badly P carries the RealSense image onto the mono image: the mean grey difference
    (truncated at 40 levels) over every ``step``-th RealSense pixel with depth, a pixel that
    lands outside the mono image or behind it costing the full 40. Lower is better.

    rs_depth h x w float32 metres; rs_grey h x w uint8; mono_grey H x W uint8 (P's target).
    """
    H, W = mono_grey.shape
    z = rs_depth[::step, ::step].astype(np.float32)
    g = rs_grey[::step, ::step].astype(np.float32)
    h, w = z.shape
    P = P.astype(np.float32)
    uu = (step * np.arange(w, dtype=np.float32))[None, :]
    vv = (step * np.arange(h, dtype=np.float32))[:, None]
    q = [z * (P[i, 0] * uu + P[i, 1] * vv + P[i, 2]) + P[i, 3] for i in range(3)]
    known = z > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.rint(q[0] / q[2])
        y = np.rint(q[1] / q[2])
        inside = known & (q[2] > 0) & (x >= 0) & (x < W) & (y >= 0) & (y < H)
    n = int(known.sum())
    if n == 0:
        return np.inf
    diff = np.abs(mono_grey[y[inside].astype(np.intp), x[inside].astype(np.intp)] - g[inside])
    return float((np.minimum(diff, 40.0).sum() + 40.0 * (n - int(inside.sum()))) / n)


def transfer_depth(P: np.ndarray, rs_depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Carry every RealSense depth pixel into the mono image through P, nearest surface winning.

    rs_depth: h x w float32 metres, NaN unknown; size: (W, H) of the mono image P maps into.
    Returns H x W float32 mono depth in metres, NaN where nothing landed.
    """
    W, H = size
    h, w = rs_depth.shape
    P = P.astype(np.float32)
    uu = np.arange(w, dtype=np.float32)[None, :]
    vv = np.arange(h, dtype=np.float32)[:, None]
    z = rs_depth.astype(np.float32, copy=False)
    # q = P (u z, v z, z, 1) = z (P[:, 0] u + P[:, 1] v + P[:, 2]) + P[:, 3], on the whole grid
    # (an outer sum per row of P: far cheaper than a 3 x N matrix product)
    q = [z * (P[i, 0] * uu + P[i, 1] * vv + P[i, 2]) + P[i, 3] for i in range(3)]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.rint(q[0] / q[2])
        y = np.rint(q[1] / q[2])
        keep = (q[2] > 0) & (z > 0) & (x >= 0) & (x < W) & (y >= 0) & (y < H)
    flat = (y[keep] * W + x[keep]).astype(np.int64)
    zm = q[2][keep]
    buf = np.full(W * H, np.inf, np.float32)
    np.minimum.at(buf, flat, zm)
    buf[np.isinf(buf)] = np.nan
    return buf.reshape(H, W)


def plane_transfer(mono_pts, rs_pts, rs_depth, size, c) -> np.ndarray | None:
    """The fallback for a scene the matches show as one plane (a wall, a table top), where the
    resection is undetermined: a RANSAC homography from the working mono image to the RealSense
    image pulls the RealSense depth across (the paper's same-depth assumption). None when under
    half of the matches fit one plane."""
    if len(mono_pts) < c["min_matches"]:
        return None
    Hm, inl = cv2.findHomography(mono_pts, rs_pts, cv2.RANSAC, c["transfer_px"])
    if Hm is None or inl.sum() < c["min_matches"] or inl.mean() < 0.5:
        return None
    flags = cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP  # Hm maps mono to RealSense pixels
    return cv2.warpPerspective(rs_depth, Hm, size, flags=flags, borderValue=float("nan"))
