"""Disparity from a rectified pair: StereoSGBM / StereoBM, the left-right check and the filters.

Decisions (measured on the Middlebury dev scenes; see docs/stereo.md):

- **Left padding.** OpenCV's matchers leave the first ``min_disparity + num_disparities`` columns
  invalid, because there the full range would reach past the right image. We pad both images on
  the left by that many columns (replicated border) and crop the result, so every pixel whose
  match lies inside the right image gets a disparity. Costs ``pad / width`` more matching time
  (+20% at 640x480 with 128 disparities) and halves the bad-pixel rate of the sample settings.
- **Left-right check.** ``lr_check="internal"`` uses SGBM's own ``disp12MaxDiff``, which derives
  the right view's disparity from the same cost volume: the check costs almost nothing.
  ``"right"`` runs a second (right) matcher and compares the two maps, as WLS does.
- **Filter.** ``"fill"`` keeps every measured disparity and fills only the pixels the checks
  rejected, with a confidence-weighted edge-aware smoother: ``FGS(d * c) / FGS(c)`` (the
  normalised-convolution form of ``cv2.ximgproc`` fastGlobalSmootherFilter, the solver inside
  DisparityWLSFilter), guided by the colour image, optionally at reduced resolution.
  ``"wls"`` is OpenCV's DisparityWLSFilter with the right matcher and its confidence map; it
  smooths measured pixels too, which on Middlebury costs accuracy. ``"none"`` leaves holes.
- Pixels whose disparity would put the match left of the right image (``x - d < 0``) cannot have
  been seen by both cameras: they become NaN rather than an extrapolated guess.
"""

from __future__ import annotations

import cv2
import numpy as np

_MODES = {
    "sgbm": cv2.StereoSGBM_MODE_SGBM,
    "sgbm_3way": cv2.StereoSGBM_MODE_SGBM_3WAY,
    "hh": cv2.StereoSGBM_MODE_HH,
    "hh4": cv2.StereoSGBM_MODE_HH4,
}


_NO_CHECK = 1_000_000  # px: a disp12MaxDiff that never rejects


_MATCHER_KEYS = (
    "matcher",
    "mode",
    "block_size",
    "p1",
    "p2",
    "prefilter_cap",
    "uniqueness",
    "speckle_window",
    "speckle_range",
    "lr_check",
    "lr_max_diff",
    "min_disparity",
    "num_disparities",
)


def make_matcher(conf: dict, channels: int, cache: dict | None = None, right: bool = False):
    """The OpenCV matcher (left, or with ``right`` its right-view twin) for a resolved ``conf``
    (see ``rigkit.stereo.DEFAULT_CONF``).

    cache: a dict the caller owns (e.g. one per pipeline). A matcher keeps its working buffers
    (the SGBM cost volume is many MiB), so reusing it saves an allocation per frame.
    """
    if cache is not None:
        key = repr((channels, right, [conf[k] for k in _MATCHER_KEYS]))
        if key not in cache:
            cache[key] = make_matcher(conf, channels, None, right)
        return cache[key]
    if right:
        return cv2.ximgproc.createRightMatcher(make_matcher(conf, channels))
    nd, md, bs = conf["num_disparities"], conf["min_disparity"], conf["block_size"]
    internal = conf["lr_check"] == "internal"
    if conf["matcher"] == "bm":
        m = cv2.StereoBM_create(numDisparities=nd, blockSize=bs)
        m.setMinDisparity(md)
        m.setUniquenessRatio(conf["uniqueness"])
        m.setSpeckleWindowSize(conf["speckle_window"])
        m.setSpeckleRange(conf["speckle_range"])
        m.setDisp12MaxDiff(int(np.ceil(conf["lr_max_diff"])) if internal else -1)
        m.setPreFilterCap(min(conf["prefilter_cap"], 63))
        return m
    area = channels * bs * bs  # OpenCV's sample scales P1, P2 by channels x block area
    return cv2.StereoSGBM_create(
        minDisparity=md,
        numDisparities=nd,
        blockSize=bs,
        P1=int(conf["p1"] * area),
        P2=int(conf["p2"] * area),
        # OpenCV 5.1's SGBM treats disp12MaxDiff <= 0 as 1 (measured): to switch its check off,
        # the difference allowed must exceed any possible disparity instead
        disp12MaxDiff=int(np.ceil(conf["lr_max_diff"])) if internal else _NO_CHECK,
        preFilterCap=conf["prefilter_cap"],
        uniquenessRatio=conf["uniqueness"],
        speckleWindowSize=conf["speckle_window"],
        speckleRange=conf["speckle_range"],
        mode=_MODES[conf["mode"]],
    )


def fixed_to_float(d16: np.ndarray, min_disparity: int) -> np.ndarray:
    """OpenCV's 16x fixed-point disparity to float32 pixels, NaN where the matcher gave up.

    Invalid pixels hold ``(min_disparity - 1) * 16``. Values within 1 px of the range's floor are
    dropped too: where the true disparity lies outside the range (or in the replicated padding)
    the cost minimum lands on the floor, and with a floor of 0 such a "match" means infinitely
    far. No value is shifted by an epsilon.
    """
    d = d16.astype(np.float32) * np.float32(1.0 / 16.0)
    d[d16 < (min_disparity + 1) * 16] = np.nan
    return d


def raw_disparity(
    left: np.ndarray, right: np.ndarray, conf: dict, cache: dict | None = None
) -> tuple[np.ndarray, object]:
    """Left-view disparity (float32 px, NaN invalid) of a rectified pair, and the matcher.

    left, right: H x W (x 3) uint8, same size. With ``conf["pad"]`` both are padded on the left so
    the first columns get the whole search range.
    """
    if conf["matcher"] == "bm" and left.ndim == 3:
        left = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY)
        right = cv2.cvtColor(right, cv2.COLOR_BGR2GRAY)
    m = make_matcher(conf, 1 if left.ndim == 2 else left.shape[2], cache)
    pad = _pad_width(conf)
    if pad:
        left = cv2.copyMakeBorder(left, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        right = cv2.copyMakeBorder(right, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
    d16 = m.compute(left, right)[:, pad:]
    return fixed_to_float(d16, conf["min_disparity"]), (cache, left, right, pad)


def right_view_check(disp: np.ndarray, state, conf: dict) -> np.ndarray:
    """Run the right matcher and drop left disparities it contradicts by more than
    ``conf["lr_max_diff"]`` px (NaN). Returns the checked copy; ``state`` from raw_disparity."""
    cache, lp, rp, pad = state
    if conf["matcher"] == "bm":
        raise ValueError("lr_check='right' needs the SGBM matcher")
    h, w = disp.shape
    # the right view's matches lie to the right: pad on the right so the last columns search fully
    rpad = conf["min_disparity"] + conf["num_disparities"]
    lp2 = cv2.copyMakeBorder(lp[:, pad:], 0, 0, 0, rpad, cv2.BORDER_REPLICATE)
    rp2 = cv2.copyMakeBorder(rp[:, pad:], 0, 0, 0, rpad, cv2.BORDER_REPLICATE)
    channels = 1 if lp.ndim == 2 else lp.shape[2]
    r16 = make_matcher(conf, channels, cache, right=True).compute(rp2, lp2)[:, :w]
    dr = -r16.astype(np.float32) * np.float32(1.0 / 16.0)  # the right matcher returns -d
    dr[r16 > -conf["min_disparity"] * 16] = np.nan
    xr = np.round(np.arange(w, dtype=np.float32)[None, :] - disp)
    ok = np.isfinite(disp) & (xr >= 0) & (xr < w)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    back = np.full_like(disp, np.nan)
    back[ok] = dr[rows[ok], xr[ok].astype(np.intp)]
    out = disp.copy()
    out[~(np.abs(back - disp) <= conf["lr_max_diff"])] = np.nan
    return out


def fill_invalid(
    disp: np.ndarray, guide: np.ndarray, lam: float, sigma: float, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Fill NaN disparities with an edge-aware, confidence-weighted smoothing of the valid ones.

    disp: H x W float32 px, NaN invalid. guide: H x W (x 3) uint8 (the left image). lam, sigma:
    fastGlobalSmootherFilter's lambda and sigma_color. scale: resolution of the smoothing (0.5
    runs it at half size, about 4x cheaper; measured values are kept at full resolution).
    Returns (filled disparity, confidence H x W float32: 1 measured, in [0, 1) filled, the
    smoothed share of measured pixels around it). Holes with no support at all stay NaN.
    """
    h, w = disp.shape
    valid = np.isfinite(disp)
    src = cv2.merge([np.nan_to_num(disp, nan=0.0), valid.astype(np.float32)])
    g = guide
    if scale != 1.0:
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        src = cv2.resize(src, size, interpolation=cv2.INTER_AREA)
        g = cv2.resize(guide, size, interpolation=cv2.INTER_AREA)
    out = cv2.ximgproc.fastGlobalSmootherFilter(g, src, lam, sigma)
    if scale != 1.0:
        out = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)
    num, den = cv2.split(out)
    holes = ~valid
    filled = disp.copy()
    confidence = valid.astype(np.float32)
    # under 0.1% support the ratio is numerical noise: leave such pixels unknown
    dh = den[holes]
    with np.errstate(divide="ignore", invalid="ignore"):
        filled[holes] = np.where(dh > 1e-3, num[holes] / dh, np.nan)
    confidence[holes] = np.where(dh > 1e-3, np.clip(dh, 0.0, 0.999), 0.0)
    return filled, confidence


def wls_filter(
    left: np.ndarray, right: np.ndarray, conf: dict, cache: dict | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's recipe: left + right SGBM, DisparityWLSFilter with its confidence map.

    Returns (disparity float32 px, confidence float32 in [0, 1]). Uses the same padding.
    """
    c = dict(conf, lr_check="right", uniqueness=0, speckle_window=0)  # WLS does its own checks
    channels = 1 if left.ndim == 2 else left.shape[2]
    m = make_matcher(c, channels, cache)
    pad = _pad_width(conf)
    lp = cv2.copyMakeBorder(left, 0, 0, pad, 0, cv2.BORDER_REPLICATE) if pad else left
    rp = cv2.copyMakeBorder(right, 0, 0, pad, 0, cv2.BORDER_REPLICATE) if pad else right
    dl = m.compute(lp, rp)
    dr = make_matcher(c, channels, cache, right=True).compute(rp, lp)
    f = cv2.ximgproc.createDisparityWLSFilter(m)
    f.setLambda(conf["wls_lambda"])
    f.setSigmaColor(conf["wls_sigma"])
    out = f.filter(dl, lp, disparity_map_right=dr)[:, pad:]
    confidence = (f.getConfidenceMap()[:, pad:] / 255.0).astype(np.float32)
    return fixed_to_float(out, conf["min_disparity"]), confidence


def drop_outside(
    disp: np.ndarray,
    conf_map: np.ndarray | None = None,
    lo: float | None = None,
    hi: float | None = None,
) -> None:
    """NaN (in place) where ``x - d < 0`` (the match would lie left of the right image) and,
    with ``lo``/``hi``, where a (filled) value leaves the searched range ``[lo, hi]``."""
    top = np.arange(disp.shape[1], dtype=np.float32)[None, :]  # x - d >= 0  <=>  d <= x
    if hi is not None:
        top = np.minimum(top, np.float32(hi))
    with np.errstate(invalid="ignore"):
        keep = disp <= top
        if lo is not None:
            keep &= disp >= np.float32(lo)
    out = ~keep  # NaN compares False, so unknown pixels are "out" too: harmless
    disp[out] = np.nan
    if conf_map is not None:
        conf_map[out] = 0.0


def _pad_width(conf: dict) -> int:
    return max(0, conf["min_disparity"] + conf["num_disparities"]) if conf["pad"] else 0
