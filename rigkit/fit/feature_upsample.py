"""Enlarging the working-size depth to the mono image's full size.

``nearest`` is the plain resize. ``edge`` re-decides only the full-size pixels that sit in a
working cell straddling a depth edge: each takes the depth of whichever of the four surrounding
working pixels is most like it in colour (the full-size mono image against the working one),
so depth edges follow the sharp image instead of the blocky grid (grey levels compare as well
as colour on the benchmark, for a third of the work). Cells away from depth edges,
nearly all of them, keep the nearest value, which bounds the cost.
"""

from __future__ import annotations

import cv2
import numpy as np


def upsample_edges(
    work: np.ndarray,
    support: np.ndarray,
    small: np.ndarray,
    mono: np.ndarray,
    max_jump: float = 0.03,
    spatial: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Colour-guided enlargement of ``work`` (h x w float32 metres, NaN unknown) and its
    ``support`` (h x w uint8) to the size of ``mono`` (H x W x 3 uint8); ``small`` is the mono
    image at h x w. ``spatial`` is the grey-level difference that one working pixel of distance
    is worth (it breaks ties towards the nearest pixel). Returns (depth H x W float32, support
    H x W uint8)."""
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
    # each full-size pixel's cell: the working pixels left/above (x0, y0) and right/below it
    u = (np.arange(W) + 0.5) * (w / W) - 0.5
    v = (np.arange(H) + 0.5) * (h / H) - 0.5
    x0 = np.clip(np.floor(u), 0, w - 2).astype(np.intp)
    y0 = np.clip(np.floor(v), 0, h - 2).astype(np.intp)
    # the full-size pixels of each edge cell form a block of at most bx x by pixels
    ey, ex = np.nonzero(edge)
    if len(ey) == 0:
        return depth, sup
    xs = np.searchsorted(x0, np.arange(w))  # first full column of each cell column
    ys = np.searchsorted(y0, np.arange(h))
    bx, by = int(np.diff(xs).max()), int(np.diff(ys).max())
    X = xs[ex][:, None, None] + np.arange(bx)[None, None, :]
    Y = ys[ey][:, None, None] + np.arange(by)[None, :, None]
    X, Y = np.broadcast_arrays(np.minimum(X, W - 1), np.minimum(Y, H - 1))
    X, Y = X.ravel(), Y.ravel()
    inside = (x0[X] == np.repeat(ex, bx * by)) & (y0[Y] == np.repeat(ey, bx * by))
    X, Y = X[inside], Y[inside]
    cy0, cx0 = y0[Y], x0[X]
    # grey levels: a third of the work of colour, and as good on the benchmark
    pix = cv2.cvtColor(mono, cv2.COLOR_BGR2GRAY)[Y, X].astype(np.int16)
    gs = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY).astype(np.int16)
    fu, fv = u[X] - cx0, v[Y] - cy0  # position inside the cell, 0..1
    costs = np.empty((4, len(Y)), np.float32)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        cy, cx = cy0 + dy, cx0 + dx
        costs[k] = np.abs(pix - gs[cy, cx]) + spatial * (np.abs(fu - dx) + np.abs(fv - dy))
        costs[k][np.isnan(work[cy, cx])] = np.inf
    k = np.argmin(costs, axis=0)
    ok = np.isfinite(costs[k, np.arange(len(Y))])
    cy, cx = cy0 + k // 2, cx0 + k % 2
    Y, X, cy, cx = Y[ok], X[ok], cy[ok], cx[ok]
    depth[Y, X] = work[cy, cx]
    sup[Y, X] = support[cy, cx]
    return depth, sup
