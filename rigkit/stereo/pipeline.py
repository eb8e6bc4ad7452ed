"""The per-pair stereo pipeline: rectify, match (StereoSGBM), check, filter, depth, clouds.

The pipeline, for rig cameras ``left`` (the view that gets depth) and ``right``:

1. ``rectify`` (:mod:`rigkit.stereo.rectify`): ``cv2.stereoRectify`` + remap tables, cached per
   camera pair; input that is already rectified skips this and keeps its own pixel grid.
2. :func:`match`: StereoSGBM (``MODE_SGBM_3WAY`` by default, the only mode that uses every core)
   or StereoBM, a left-right check and a filter (``rigkit.stereo.match`` explains each choice).
   Disparity is float32 pixels, ``x_left - x_right`` on the (rectified) left grid, NaN unknown.
3. :func:`disparity_to_depth` and :func:`point_cloud` through Q (``cv2.reprojectImageTo3D``).

Named presets (``PRESETS``) merge over ``DEFAULT_CONF`` (``options.py`` declares every option);
the disparity range comes from the rig (focal length, baseline, doffs) and a near/far range in
metres unless given in pixels.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from .. import _check
from ..errors import InputError, RigkitError
from ..rig import Rig
from .match import drop_outside, fill_invalid, raw_disparity, right_view_check, wls_filter
from .options import DEFAULT_CONF, PRESETS, resolve_conf
from .rectify import Rectification, RectificationCache

__all__ = [
    "DEFAULT_CONF",
    "PRESETS",
    "StereoFrame",
    "StereoPipeline",
    "StereoResult",
    "disparity",
    "disparity_range",
    "disparity_to_depth",
    "match",
    "point_cloud",
    "resolve_conf",
]


@dataclass
class StereoResult:
    """Disparity of a rectified pair.

    disparity: H x W float32 pixels (``x_left - x_right`` on the left grid), NaN unknown.
    confidence: H x W float32 in [0, 1]: 1 measured and checked, below 1 filled, 0 unknown.
    info: the schema of ``rigkit.fit.base.DepthResult``: ``"timings"`` (seconds: ``"match"``,
    ``"filter"``, ``"total"``; ``StereoPipeline`` adds ``"rectify"``), ``"counts"`` (pixels:
    ``"pixels"``, ``"measured"`` with confidence 1, ``"valid"`` with a disparity) and ``"conf"``
    (the resolved configuration).
    """

    disparity: np.ndarray
    confidence: np.ndarray
    info: dict = field(default_factory=dict)


def _counts(disp: np.ndarray, confidence: np.ndarray) -> dict[str, int]:
    return {
        "pixels": int(disp.size),
        "measured": int(np.count_nonzero(confidence >= 1)),
        "valid": int(np.count_nonzero(np.isfinite(disp))),
    }


def disparity_range(
    fB: float, doffs: float, near: float, far: float, width: int | None = None
) -> tuple[int, int]:
    """(min_disparity, num_disparities) covering depths ``near``..``far`` metres.

    fB: focal length (px) x baseline (m); doffs: cx_right - cx_left (px), so that
    ``d = fB / Z - doffs``. num_disparities is rounded up to a multiple of 16 (OpenCV's rule) and,
    with ``width``, capped so the search stays narrower than the image.
    """
    if not (near > 0 and far > near):
        raise InputError(f"need 0 < near < far (metres), got near={near}, far={far}")
    d_min = math.floor(fB / far - doffs)
    d_max = math.ceil(fB / near - doffs)
    num = 16 * math.ceil((d_max - d_min + 1) / 16)
    if width is not None and num > width:
        num = max(16, 16 * ((width - 1) // 16))
    return d_min, num


def match(
    left: np.ndarray, right: np.ndarray, conf: dict, matchers: dict | None = None
) -> StereoResult:
    """Disparity of a rectified pair with matcher, check and filter from ``conf``.

    left, right: H x W x 3 (or H x W) uint8, same size, rectified (epipolar lines are rows).
    conf: from :func:`resolve_conf`, with ``min_disparity`` and ``num_disparities`` set (px).
    matchers: optional dict the caller keeps between frames, so OpenCV's matchers (and their
    buffers) are built once.
    """
    _check.image(left, "left")
    _check.image(right, "right")
    if left.shape != right.shape or left.dtype != np.uint8 or right.dtype != np.uint8:
        raise InputError(
            f"left and right must be uint8 images of one shape, got {left.shape} {left.dtype} "
            f"and {right.shape} {right.dtype}"
        )
    if conf.get("num_disparities") is None or conf.get("min_disparity") is None:
        raise InputError("conf needs min_disparity and num_disparities (or a rig and near/far)")
    if conf["num_disparities"] % 16 or conf["num_disparities"] <= 0:
        raise InputError(
            f"num_disparities must be a positive multiple of 16, got {conf['num_disparities']}"
        )
    s = conf["downscale"]
    if s > 1:
        return _match_downscaled(left, right, conf, s, matchers)
    t0 = time.perf_counter()
    timings: dict = {}
    if conf["filter"] == "wls":
        disp, confidence = wls_filter(left, right, conf, matchers)
        timings["match"] = time.perf_counter() - t0  # the WLS filter needs the two matchers'
    else:
        disp, state = raw_disparity(left, right, conf, matchers)
        if conf["lr_check"] == "right":
            disp = right_view_check(disp, state, conf)
        t1 = time.perf_counter()
        timings["match"] = t1 - t0
        if conf["filter"] == "fill":
            disp, confidence = fill_invalid(
                disp, left, conf["fill_lambda"], conf["fill_sigma"], conf["fill_scale"]
            )
        else:
            confidence = np.isfinite(disp).astype(np.float32)
        timings["filter"] = time.perf_counter() - t1
    # a fill far from measured pixels is a ratio of two tiny numbers: keep it inside the range
    lo, hi = _search_range(conf)
    drop_outside(disp, confidence, lo, hi)
    _apply_min_confidence(disp, confidence, conf["min_confidence"])
    timings["total"] = time.perf_counter() - t0
    info = {"timings": timings, "counts": _counts(disp, confidence), "conf": dict(conf)}
    return StereoResult(disp, confidence, info)


def _search_range(conf: dict) -> tuple[float, float]:
    """The disparities a match can take: above the range's floor (see ``fixed_to_float``) up to
    its last value."""
    md = conf["min_disparity"]
    return float(md + 1), float(md + conf["num_disparities"] - 1)


def _apply_min_confidence(disp: np.ndarray, confidence: np.ndarray, threshold: float) -> None:
    if threshold > 0:
        low = confidence < threshold
        disp[low] = np.nan
        confidence[low] = 0.0


def _match_downscaled(left, right, conf: dict, s: int, matchers: dict | None) -> StereoResult:
    """Match at 1/s resolution (range scaled to match) and bring the result back up."""
    t0 = time.perf_counter()
    h, w = left.shape[:2]
    ws, hs = max(1, round(w / s)), max(1, round(h / s))
    ls = cv2.resize(left, (ws, hs), interpolation=cv2.INTER_AREA)
    rs = cv2.resize(right, (ws, hs), interpolation=cv2.INTER_AREA)
    sx = w / ws
    md = math.floor(conf["min_disparity"] / sx)
    nd = 16 * math.ceil(math.ceil((conf["min_disparity"] + conf["num_disparities"]) / sx - md) / 16)
    small = match(ls, rs, dict(conf, downscale=1, min_disparity=md, num_disparities=nd), matchers)
    d = small.disparity
    # linear interpolation where the map is dense; nearest keeps holes from spreading
    interp = cv2.INTER_LINEAR if np.isfinite(d).all() else cv2.INTER_NEAREST
    disp = (cv2.resize(d, (w, h), interpolation=interp) * np.float32(sx)).astype(np.float32)
    confidence = cv2.resize(small.confidence, (w, h), interpolation=cv2.INTER_NEAREST)
    drop_outside(disp, confidence, *_search_range(conf))
    _apply_min_confidence(disp, confidence, conf["min_confidence"])
    timings = {**small.info["timings"], "total": time.perf_counter() - t0}
    info = {"timings": timings, "counts": _counts(disp, confidence), "conf": dict(conf)}
    return StereoResult(disp, confidence, info)


def disparity(
    left: np.ndarray, right: np.ndarray, conf: dict | None = None, preset: str = "balanced"
) -> np.ndarray:
    """H x W float32 disparity (px, NaN unknown) of a rectified pair; see :func:`match`.

    conf: options merged over ``preset`` (must fix min_disparity and num_disparities).
    """
    return match(left, right, resolve_conf(preset, conf)).disparity


def disparity_to_depth(disp: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Z in metres (H x W float32, NaN unknown) from disparity (H x W float32 px) and Q.

    The z of ``cv2.reprojectImageTo3D``: ``Z = Q[2,3] / (Q[3,2] d + Q[3,3])``, i.e.
    ``f B / (d + doffs)``. Pixels where ``d + doffs <= 0`` (at or beyond infinity) are NaN.
    """
    d = np.asarray(disp, np.float32)
    if d.ndim != 2:
        raise InputError(f"disp must be H x W, got shape {d.shape}")
    Q = np.asarray(Q, np.float64)
    if Q.shape != (4, 4):
        raise InputError(f"Q must be 4 x 4, got shape {Q.shape}")
    # float32 keeps 7 significant digits, far below stereo's own depth error
    w = np.float32(Q[3, 2]) * d + np.float32(Q[3, 3])
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(Q[2, 3]) / w
    z[~(w > 0)] = np.nan  # also NaN where d is NaN: the comparison is False there
    return z


def point_cloud(
    disp: np.ndarray,
    Q: np.ndarray,
    colors: np.ndarray | None = None,
    R_left: np.ndarray | None = None,
    max_depth: float | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """3D points of every pixel with a disparity, through ``cv2.reprojectImageTo3D``.

    disp: H x W float32 px (NaN unknown). Q: 4 x 4. colors: optional H x W x 3 uint8 BGR image
    on the same grid. R_left: optional rectifying rotation (``Rectification.R_left``); when given,
    points are returned in the original left camera's frame instead of the rectified one.
    max_depth: drop points farther than this (metres).
    Returns (N x 3 float32 metres, N x 3 uint8 BGR or None).
    """
    d = np.asarray(disp, np.float32)
    if d.ndim != 2:
        raise InputError(f"disp must be H x W, got shape {d.shape}")
    xyz = cv2.reprojectImageTo3D(d, np.asarray(Q, np.float64))
    z = disparity_to_depth(d, Q)  # same z; its NaN marks the pixels with no valid depth
    keep = np.isfinite(z)
    if max_depth is not None:
        keep &= z <= max_depth
    pts = xyz[keep].astype(np.float32)
    if R_left is not None:
        pts = (pts @ np.asarray(R_left, np.float32)).astype(np.float32)  # X_left = R^T X_rect
    cols = None
    if colors is not None:
        colors = _check.bgr(colors, "colors")
        if colors.shape[:2] != d.shape:
            raise InputError(f"colors is {colors.shape[:2]} but disp is {d.shape}")
        cols = colors[keep]
    return pts, cols


@dataclass
class StereoFrame:
    """One processed pair: disparity, confidence and depth on the rectified left grid.

    left_rect: the rectified left image (H x W x 3 uint8), the colours for a point cloud.
    rect: the Rectification (K of the rectified view, Q, R_left). depth: H x W float32 metres.
    """

    disparity: np.ndarray
    confidence: np.ndarray
    depth: np.ndarray
    left_rect: np.ndarray
    rect: Rectification
    info: dict


@dataclass
class StereoPipeline:
    """Depth for a sequence of pairs from two rig cameras; rectification is computed once.

    rig: the Rig; left/right: camera names (``left`` gets depth). rectified: the input is
    already rectified (skip the remap; depth from the rig's K, baseline and cx difference).
    preset/options: see :func:`resolve_conf`. The disparity range comes from the rig and
    ``near``/``far`` unless options set ``min_disparity`` and ``num_disparities``.
    """

    rig: Rig
    left: str = "left"
    right: str = "right"
    rectified: bool = False
    preset: str = "balanced"
    options: dict = field(default_factory=dict)
    cache: RectificationCache = field(default_factory=RectificationCache)

    def __post_init__(self):
        self.conf = resolve_conf(self.preset, self.options)
        self._matchers: dict = {}  # OpenCV matchers, reused from frame to frame
        rect = self.rectification
        given = [self.conf[k] is not None for k in ("min_disparity", "num_disparities")]
        if any(given) and not all(given):
            raise InputError("set both min_disparity and num_disparities, or neither")
        if not any(given):
            md, nd = disparity_range(
                rect.fB, rect.doffs, self.conf["near"], self.conf["far"], rect.size[0]
            )
            self.conf["min_disparity"], self.conf["num_disparities"] = md, nd

    @property
    def rectification(self) -> Rectification:
        return self.cache.get(
            self.rig, self.left, self.right, self.rectified, self.conf["rectify_alpha"]
        )

    def process(self, left: np.ndarray, right: np.ndarray) -> StereoFrame:
        """Rectify (unless already), match and filter one pair; depth on the left grid.

        left, right: uint8 images at the two cameras' sizes. Raises RigkitError on a size
        mismatch with the rig.
        """
        t0 = time.perf_counter()
        rect = self.rectification
        try:
            lr, rr = rect.apply(left, right)
        except InputError as exc:
            raise RigkitError(f"{exc}; give images at the calibrated resolution") from None
        t1 = time.perf_counter()
        res = match(lr, rr, self.conf, self._matchers)
        depth = disparity_to_depth(res.disparity, rect.Q)
        timings = {"rectify": t1 - t0, **res.info["timings"], "total": time.perf_counter() - t0}
        info = dict(res.info, timings=timings)
        return StereoFrame(res.disparity, res.confidence, depth, lr, rect, info)
