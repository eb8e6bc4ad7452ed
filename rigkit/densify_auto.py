"""``auto``'s hole fill: ``densify.fill_holes`` with the strip outside the RealSense's view
continued along the rows, and optionally the median of three edge-aware fills.

``fill_auto`` fills the pixels that ``rigkit.densify.fill_holes`` fills (the same support codes,
the same ``reach``, marked FILLED), with ``fill_holes``' value, and adds:

- **Rows for the strip outside the view** (``rows_beyond_reach``, ``auto``'s ``fill_all``).
  Pixels outside the RealSense's view (``row_codes``, OUTSIDE) farther than ``reach`` from
  known depth take their **row background** (the farther of the nearest known depths left and
  right in the row; in the strip beside the image, the nearest known depth along the row) where
  the row holds known depth, before ``densify.fill_nearest`` finishes the rest with the nearest
  depth in any direction. The strip the RealSense cannot see lies along the baseline, which
  runs along the rows (as ``fill_holes``' background prior assumes), so the row keeps the
  surface that the strip continues.
- **The median of three fills** (``median=True``, ``auto``'s default ``fill_method=median``). Each
  filled pixel takes the median of three normalized convolutions of the same far-side sources
  (``densify.far_side``: the background prior), each guided by the mono image in its own way:
  ``fill_holes`` itself (OpenCV's guided filter, radius 8, then its coarse levels); OpenCV's
  fast global smoother (``cv2.ximgproc.createFastGlobalSmootherFilter``, lambda 10, sigma
  colour 8), ``FGS(z * w) / FGS(w)``; OpenCV's domain transform (``cv2.ximgproc.createDTFilter``,
  recursive, sigma spatial 30, sigma colour 32), the same way. They err in different places
  (the guided filter's window blends two surfaces near an edge, the global filters leak along
  weak colour edges) and the median keeps the value two agree on. Kept local (lambda 10, 30
  px): with lambda 100 and 100 px the two global filters leaked along the same weak edges of a
  poor guide (low contrast, blur, plain patches) and outvoted the guided filter. With it,
  the ``row_codes`` pixels that the full-size guided filter does not reach (no far-side source
  within about twice its radius: ``fill_holes``' own test) take their row background too
  (measured as one configuration with the median).

Measured in ``benchmarks/fill_auto.py`` against each part and the library baselines alone
(docs/selfcal.md, "The fill").
"""

from __future__ import annotations

import cv2
import numpy as np

from . import densify
from .support import Support

# the two global filters kept local (FGS lambda 10, DT sigma spatial 30 px): with lambda 100 and
# 100 px they leaked across the plain patches and blurred edges of the low-texture variants;
# chosen on the frames that are not the criterion's (docs/selfcal.md, "The fill")
FGS_LAMBDA, FGS_SIGMA = 10.0, 8.0  # OpenCV's FGS: smoothness, colour sigma (grey levels)
DT_SIGMA_S, DT_SIGMA_C = 30.0, 32.0  # OpenCV's domain transform: spatial (px), colour sigma
ROW_CODES = (Support.OUTSIDE,)
# the global filters' weight decays across each colour edge (the domain transform's by
# exp(-contrast / sigma) per edge), so a hole behind several edges still has a well-defined
# ratio at a weight of 1e-4 or less: 1e-3 left 31 % of art's pixels without the domain
# transform's value, 1e-6 scores 0.9045 against 0.9032 on the degraded seeds 1 and 2
# (benchmarks/fill_auto.py; not the dev frames); float32 holds the ratio far below that
_MIN_WEIGHT = 1e-6


def fill_auto(
    depth: np.ndarray,
    guide: np.ndarray,
    support: np.ndarray | None = None,
    reach: float = 24.0,
    sigma_color: float = 16.0,
    fill_codes=densify.DEFAULT_FILL_CODES,
    radius: int = 8,
    jump: float = 0.1,
    row_codes=ROW_CODES,
    rows_beyond_reach: bool = False,
    median: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """``rigkit.densify.fill_holes``, with rows for the strip outside the view and optionally
    the median of three fills (module docstring).

    depth: H x W float32 metres, NaN unknown. guide: H x W x 3 uint8 BGR (or H x W grey) image
    of the same camera. support: H x W uint8 ``Support`` codes, or None. reach, sigma_color,
    fill_codes, radius, jump: as ``fill_holes`` (which checks them). row_codes: the codes (of
    those in fill_codes) that the rows rules apply to. rows_beyond_reach: their pixels farther
    than ``reach`` from known depth take their row background, where their row holds known
    depth (the rest stays unknown: ``densify.fill_nearest`` completes the map). median: every
    filled pixel takes the median of the three fills, and the ``row_codes`` pixels that the
    full-size guided filter does not reach take their row background too. Returns (depth
    H x W float32 metres, support H x W uint8 with filled pixels FILLED): new arrays; known
    pixels keep their depth.
    """
    out, sup, sources = densify.fill_holes_sources(
        depth, guide, support, reach, sigma_color, fill_codes, radius, jump
    )
    if sources is None:  # nothing to fill, or nothing known to fill from
        return out, sup
    unknown = ~(np.asarray(depth) > 0)  # True for NaN
    codes = (
        np.where(unknown, Support.UNKNOWN, Support.OBSERVED).astype(np.uint8)
        if support is None
        else np.asarray(support).astype(np.uint8)
    )
    lut = (_lut(row_codes) & _lut(fill_codes)).view(np.uint8)
    rows = cv2.LUT(codes, lut).view(bool) & unknown  # a row code, to fill
    left = rows & (sup != Support.FILLED) if rows_beyond_reach else None  # beyond reach
    has_left = left is not None and left.any()
    if not (median or has_left):
        return out, sup
    background, src, zsrc = sources.background, sources.src, sources.zsrc
    new = (sup == Support.FILLED) & unknown
    if median and new.any():
        fgs = cv2.ximgproc.createFastGlobalSmootherFilter(guide, FGS_LAMBDA, FGS_SIGMA)
        dt = cv2.ximgproc.createDTFilter(guide, DT_SIGMA_S, DT_SIGMA_C, cv2.ximgproc.DTF_RF)
        a = out[new]
        b = _normalized(fgs, src, zsrc)[new]
        c = _normalized(dt, src, zsrc)[new]
        # median of three; where a global filter found no source, the guided filter's value
        both = (b > 0) & (c > 0)
        med = np.maximum(np.minimum(a, b), np.minimum(np.maximum(a, b), c))
        out[new] = np.where(both, med, a)
        rows_new = rows & new
        if rows_new.any():
            # not reached at full size: fill_holes' own test (its guided filter's weight)
            far = ~(sources.den > densify.MIN_WEIGHT)
            take = rows_new & far & (background > 0)
            out[take] = background[take]
    if has_left:
        take = left & (background > 0)
        out[take] = background[take]
        sup[take] = Support.FILLED
    return out, sup


def _normalized(f, w: np.ndarray, zw: np.ndarray) -> np.ndarray:
    """f(z w) / f(w) (float32 metres), 0 where the filtered weight is under _MIN_WEIGHT."""
    num, den = f.filter(zw), f.filter(w)
    est = np.zeros_like(num)
    np.divide(num, den, out=est, where=den > _MIN_WEIGHT)
    return est


def _lut(codes) -> np.ndarray:
    lut = np.zeros(256, bool)
    lut[[int(c) for c in codes]] = True
    return lut
