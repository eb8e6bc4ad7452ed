"""Enlarging the working-size depth to the mono image's full size.

``nearest`` is the plain resize. ``edge`` re-decides only the full-size pixels that sit in a
working cell straddling a depth edge: each takes the depth of whichever of the four surrounding
working pixels is most like it in colour (the full-size mono image against the working one),
so depth edges follow the sharp image instead of the blocky grid. Cells away from depth edges,
nearly all of them, keep the nearest value, which bounds the cost.
"""

from __future__ import annotations

import cv2
import numpy as np


def _starts(n_small: int, n_full: int) -> np.ndarray:
    """For each working index i, the first full index X whose centre maps at or after i:
    X = ceil((i + 0.5) * n_full / n_small - 0.5); n_small + 1 entries (the last is n_full)."""
    i = np.arange(n_small + 1, dtype=np.float64)
    return np.clip(np.ceil((i + 0.5) * n_full / n_small - 0.5), 0, n_full).astype(np.int64)


def upsample_edges(
    work: np.ndarray,
    support: np.ndarray,
    small: np.ndarray,
    mono: np.ndarray,
    max_jump: float = 0.03,
    spatial: float = 8.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Colour-guided enlargement of ``work`` (h x w float32 metres, NaN unknown) and its
    ``support`` (h x w uint8) to the size of ``mono`` (H x W x 3 uint8); ``small`` is the mono
    image at h x w. ``spatial`` is the colour difference (sum over BGR) that one working pixel of
    distance is worth. Returns (depth H x W float32, support H x W uint8)."""
    h, w = work.shape
    H, W = mono.shape[:2]
    depth = cv2.resize(work, (W, H), interpolation=cv2.INTER_NEAREST)
    sup = cv2.resize(support, (W, H), interpolation=cv2.INTER_NEAREST)
    if h < 2 or w < 2:
        return depth, sup
    # cells (y, x)-(y+1, x+1) holding a depth edge or a known/unknown border
    c = [work[:-1, :-1], work[:-1, 1:], work[1:, :-1], work[1:, 1:]]
    with np.errstate(invalid="ignore"):
        lo = np.fmin(np.fmin(c[0], c[1]), np.fmin(c[2], c[3]))
        hi = np.fmax(np.fmax(c[0], c[1]), np.fmax(c[2], c[3]))
        mixed = np.isnan(c[0]) | np.isnan(c[1]) | np.isnan(c[2]) | np.isnan(c[3])
        edge = (hi > lo * (1 + max_jump)) | (mixed & np.isfinite(hi))
    ey, ex = np.nonzero(edge)
    if len(ey) == 0:
        return depth, sup
    # full-size pixels whose centres fall between the cell's four working centres
    xs, ys = _starts(w, W), _starts(h, H)
    x0, x1 = xs[ex], xs[ex + 1]
    y0, y1 = ys[ey], ys[ey + 1]
    bx, by = int((x1 - x0).max()), int((y1 - y0).max())
    ox = np.arange(bx)
    oy = np.arange(by)
    X = x0[:, None, None] + ox[None, None, :]
    Y = y0[:, None, None] + oy[None, :, None]
    valid = (X < x1[:, None, None]) & (Y < y1[:, None, None])
    X, Y = np.broadcast_arrays(X, Y)
    cell = np.broadcast_to(np.arange(len(ey))[:, None, None], X.shape)
    X, Y, cell = X[valid], Y[valid], cell[valid]
    # continuous working coordinates of those centres
    u = (X + 0.5) * (w / W) - 0.5
    v = (Y + 0.5) * (h / H) - 0.5
    pix = mono[Y, X].astype(np.int16)
    best = np.full(len(X), np.inf, np.float32)
    choice = np.zeros((len(X), 2), np.int64)
    for dy in (0, 1):
        for dx in (0, 1):
            cy, cx = ey[cell] + dy, ex[cell] + dx
            cost = np.abs(pix - small[cy, cx].astype(np.int16)).sum(1).astype(np.float32)
            cost += spatial * (np.abs(u - cx) + np.abs(v - cy)).astype(np.float32)
            cost[np.isnan(work[cy, cx])] = np.inf
            better = cost < best
            best[better] = cost[better]
            choice[better] = np.stack([cy[better], cx[better]], 1)
    ok = np.isfinite(best)
    depth[Y[ok], X[ok]] = work[choice[ok, 0], choice[ok, 1]]
    sup[Y[ok], X[ok]] = support[choice[ok, 0], choice[ok, 1]]
    return depth, sup
