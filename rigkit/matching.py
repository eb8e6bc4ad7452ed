"""Feature matching between the (resized) mono image and the RealSense colour image.

Step 2 of the paper's method: detect feature points in both images, match them, reject bad matches
(Lowe's ratio test, then RANSAC on a fundamental matrix), and read the RealSense depth at each
match. Free functions on arrays; the ``feature`` fitter (``rigkit.fit.feature``) chains them,
and self-calibration (``rigkit.calib.selfcal``) matches with the same code: so it lives below
both layers.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import InputError, RigkitError

# corroborated_depth's tests (rigkit.fit.feature_options declares them as feature's outlier_test)
OUTLIER_TESTS = ("neighbours", "drop", "median3", "median5", "none")


@dataclass
class Matches:
    """Matched points. mono, rs: N x 2 float32 pixel coordinates (x, y) in the working mono image
    and in the RealSense colour image; n_keypoints: (mono, rs) keypoint counts; n_ratio: matches
    that passed the ratio test; n_ransac: that also passed RANSAC."""

    mono: np.ndarray
    rs: np.ndarray
    n_keypoints: tuple[int, int] = (0, 0)
    n_ratio: int = 0
    n_ransac: int = 0

    def __len__(self) -> int:
        return len(self.mono)


def resize_to(img: np.ndarray, size: tuple[int, int], fast: bool = False, interp=None):
    """Resize an image to ``size`` = (width, height).

    fast=False uses ``interp`` (default INTER_AREA, the anti-aliased reduction). fast=True first
    subsamples with INTER_LINEAR to about twice the target, then INTER_AREA: the same look for
    feature matching at a tenth of the cost for a 4384x3288 source (INTER_AREA reads every pixel).
    """
    w, h = size
    if fast and img.shape[1] > 4 * w and img.shape[0] > 4 * h:
        img = cv2.resize(img, (2 * w, 2 * h), interpolation=cv2.INTER_LINEAR)
        return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if interp is None else interp)


def _detector(name: str, n_features: int):
    if name == "sift":
        # precise upscaling: without it OpenCV's doubled first octave puts every keypoint
        # 0.25 px right of and below the feature (tests/test_matching.py; docs/facts.md)
        return cv2.SIFT_create(nfeatures=n_features, enable_precise_upscale=True), cv2.NORM_L2
    if name == "sift_default":  # OpenCV's default, 0.25 px offset included: for comparison
        return cv2.SIFT_create(nfeatures=n_features), cv2.NORM_L2
    if name == "orb":
        # FAST threshold 10 (OpenCV's 20 finds too few corners in soft, low-contrast images)
        return cv2.ORB_create(nfeatures=n_features, fastThreshold=10), cv2.NORM_HAMMING
    if name == "orb_dense":  # the low-texture retry: more corners, a FAST threshold of 4
        return cv2.ORB_create(nfeatures=n_features, fastThreshold=4), cv2.NORM_HAMMING
    if name == "akaze":
        return cv2.AKAZE_create(), cv2.NORM_HAMMING
    raise ValueError(
        f"unknown detector {name!r}; choose sift, orb, orb_dense, akaze or sift_default"
    )


def match_features(
    mono_grey: np.ndarray,
    rs_grey: np.ndarray,
    detector: str = "sift",
    n_features: int = 0,
    ratio: float = 0.75,
    ransac: str = "fundamental",
    ransac_px: float = 3.0,
    min_matches: int = 8,
    unique: bool = False,
) -> Matches:
    """Detect, match and filter feature points between two grey uint8 images.

    Matching is exact brute force (FLANN would only approximate it, and not repeatably), keeping a
    match when its best distance is below ``ratio`` times the second best. ``ransac`` is
    "fundamental" (any static 3-D scene seen from two positions), "homography" (a plane, or a
    pure rotation) or "none". Returns :class:`Matches` (possibly empty, never raises for
    textureless input). ``unique`` keeps only the closest of several mono points matched to one
    RealSense pixel.
    """
    det, norm = _detector(detector, n_features)
    k1, d1 = det.detectAndCompute(mono_grey, None)
    k2, d2 = det.detectAndCompute(rs_grey, None)
    nk = (len(k1), len(k2))
    empty = np.zeros((0, 2), np.float32)
    if d1 is None or d2 is None or len(k1) < 2 or len(k2) < 2:
        return Matches(empty, empty, nk)
    knn = cv2.BFMatcher(norm).knnMatch(d1, d2, k=2)
    good = [m[0] for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    if not good:
        return Matches(empty, empty, nk)
    p1 = np.float32([k1[m.queryIdx].pt for m in good])
    p2 = np.float32([k2[m.trainIdx].pt for m in good])
    n_ratio = len(good)
    if unique:  # one RealSense point may attract several mono points: keep the closest
        order = np.argsort([m.distance for m in good], kind="stable")
        _, first = np.unique(np.round(p2[order]).astype(np.int32), axis=0, return_index=True)
        keep = np.sort(order[first])
        p1, p2 = p1[keep], p2[keep]
    if ransac != "none":
        if len(p1) < max(min_matches, 8):
            return Matches(empty, empty, nk, n_ratio)
        if ransac == "fundamental":
            _, inl = cv2.findFundamentalMat(p1, p2, cv2.FM_RANSAC, ransac_px, 0.99)
        elif ransac == "homography":
            _, inl = cv2.findHomography(p1, p2, cv2.RANSAC, ransac_px)
        else:
            raise ValueError(f"unknown ransac model {ransac!r}")
        if inl is None:
            return Matches(empty, empty, nk, n_ratio)
        inl = inl.ravel().astype(bool)
        p1, p2 = p1[inl], p2[inl]
    return Matches(p1, p2, nk, n_ratio, len(p1))


def sample_depth(
    rs_depth: np.ndarray,
    pts: np.ndarray,
    edge_jump: float | None = None,
    radius: int = 2,
    hole_is_edge: bool = False,
) -> np.ndarray:
    """RealSense depth (float32 metres, NaN unknown) at N x 2 pixel points, nearest pixel.

    With ``edge_jump`` set, a point whose (2 radius + 1)^2 neighbourhood spans a relative depth
    range above it gets NaN: a corner on an object's outline often reads the depth of the
    surface behind it, so its depth is not to be trusted. The unknown pixels of the
    neighbourhood are left out of that range; with ``hole_is_edge`` a neighbourhood that holds
    one gets NaN too (a RealSense leaves a band of unknown depth on the far side of an edge,
    which hides the jump from the range test: ``rigkit.calib.selfcal``).
    """
    h, w = rs_depth.shape
    xi = np.clip(np.round(pts[:, 0]).astype(np.int64), 0, w - 1)
    yi = np.clip(np.round(pts[:, 1]).astype(np.int64), 0, h - 1)
    z = rs_depth[yi, xi].astype(np.float32)
    if edge_jump is not None and len(z):
        k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
        known = np.isfinite(rs_depth)
        hi = cv2.dilate(np.where(known, rs_depth, 0).astype(np.float32), k)
        lo = cv2.erode(np.where(known, rs_depth, np.inf).astype(np.float32), k)
        bad = ~(hi[yi, xi] <= lo[yi, xi] * (1 + edge_jump))
        if hole_is_edge:
            bad |= cv2.erode(known.view(np.uint8), k)[yi, xi] == 0
        z[bad] = np.nan
    return z


# the 8 neighbours of a pixel, as offsets into the depth padded by one pixel
_RING = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1), (2, 2))


def corroborated_depth(
    depth: np.ndarray,
    test: str = "neighbours",
    tol: float = 0.05,
    agree: int = 2,
    max_depth: float | None = None,
) -> tuple[np.ndarray, int]:
    """The RealSense depth with no pixel left that its neighbours do not corroborate, before
    any of it is matched or carried: a flying pixel at an edge or a wild far reading must not
    spread.

    depth: h x w float32 metres, NaN unknown. A reading beyond ``max_depth`` metres (None: no
    limit) is no measurement. Then ``test``:

    - "neighbours": a pixel is corroborated when at least ``agree`` of its 8 neighbours lie
      within ``tol`` (relative) of it (a surface continues, an isolated outlier does not; an
      object's corner has 3 neighbours on it, a one-pixel line 2). Corroborated pixels are
      kept exactly. Any other, and any unknown pixel (a reading beyond ``max_depth`` among
      them), takes the lower median of its known neighbours when at least 5 of the 8 lie
      within ``tol`` of it (it sits inside one surface), else is unknown: nothing is made
      up at an edge, nor grows at a hole's or a far region's border. A hole left inside a
      surface would cost more: the hole fill after the transfer takes the far side at every
      edge (docs/feature.md).
    - "drop": the same test; an uncorroborated pixel becomes unknown.
    - "median3" / "median5": the library baseline, ``cv2.medianBlur`` of the depth in
      millimetres (holes as 0) replacing every known pixel (unknown where the median is 0).
    - "none": only the range test.

    Returns (new h x w float32 depth, how many known pixels were beyond ``max_depth`` or
    failed the test: replaced or made unknown; for the medians, moved by over ``tol`` or made
    unknown).
    """
    if test not in OUTLIER_TESTS:
        raise InputError(f"unknown outlier_test {test!r}; choose {', '.join(OUTLIER_TESTS)}")
    if not (isinstance(depth, np.ndarray) and depth.ndim == 2):
        raise InputError(f"depth must be an h x w array, got {getattr(depth, 'shape', depth)!r}")
    if not 0 < tol < 1:
        raise InputError(f"outlier_tol must lie between 0 and 1 (relative), got {tol!r}")
    if agree not in range(9):
        raise InputError(f"outlier_agree must be a whole number from 0 to 8, got {agree!r}")
    if max_depth is not None and not max_depth > 0:
        raise InputError(f"max_depth must be a positive number of metres, got {max_depth!r}")
    z = depth.astype(np.float32, copy=True)
    n_out = 0  # readings beyond max_depth, then those the test rejects
    if max_depth is not None:
        with np.errstate(invalid="ignore"):
            far = z > np.float32(max_depth)
        n_out = int(np.count_nonzero(far))
        z[far] = np.nan
    if test in ("neighbours", "drop"):
        known = np.isfinite(z)
        pad = np.pad(z, 1, constant_values=np.nan)
        lim = np.float32(tol) * z
        # first the cheap case, for nearly every pixel: both row neighbours agree
        d = np.abs(np.diff(z, axis=1))
        easy = np.zeros(z.shape, bool)
        with np.errstate(invalid="ignore"):  # NaN: no agreement
            easy[:, 1:-1] = (d[:, 1:] <= lim[:, 1:-1]) & (d[:, :-1] <= lim[:, 1:-1])
        ys, xs = _where(known & ~easy)
        ring = np.stack([pad[ys + dy, xs + dx] for dy, dx in _RING], axis=1)
        with np.errstate(invalid="ignore"):
            count = np.sum(np.abs(ring - z[ys, xs, None]) <= lim[ys, xs, None], axis=1)
        bad_y, bad_x = ys[count < agree], xs[count < agree]
        n_out += len(bad_y)
        if test == "drop":
            z[bad_y, bad_x] = np.nan
        else:
            near = cv2.boxFilter(known.astype(np.uint8), -1, (3, 3), normalize=False) - known
            hy, hx = _where(~known & (near >= 5))
            ys, xs = np.concatenate([bad_y, hy]), np.concatenate([bad_x, hx])
            win = np.sort(np.stack([pad[ys + dy, xs + dx] for dy, dx in _RING], axis=1), 1)
            # the lower median of the known ones (NaN sorts last): a depth one neighbour has,
            # never the mean of two across an edge
            k = np.count_nonzero(np.isfinite(win), axis=1)
            med = np.take_along_axis(win, np.maximum(k - 1, 0)[:, None] // 2, 1)[:, 0]
            with np.errstate(invalid="ignore"):
                one_surface = np.sum(np.abs(win - med[:, None]) <= tol * med[:, None], 1) >= 5
            z[ys, xs] = np.where(one_surface, med, np.float32(np.nan))
    elif test in ("median3", "median5"):
        known = np.isfinite(z)
        mm = np.round(np.where(known, z, 0) * 1000).clip(0, 65535).astype(np.uint16)
        med = cv2.medianBlur(mm, int(test[-1])).astype(np.float32) / np.float32(1000)
        with np.errstate(invalid="ignore"):
            n_out += int(np.count_nonzero(known & ~(np.abs(med - z) <= np.float32(tol) * z)))
        z = np.where(known & (med > 0), med, np.float32(np.nan)).astype(np.float32)
    return z, n_out


def _where(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) of a 2-D mask's true pixels; flatnonzero is faster than nonzero."""
    return np.divmod(np.flatnonzero(mask), mask.shape[1])


def matches_with_depth(g1: np.ndarray, g2: np.ndarray, rs_depth: np.ndarray, c: dict):
    """Step 2 with the fitter's options ``c``: match the grey working mono image ``g1`` with the
    grey RealSense image ``g2`` and read the depth (h x w float32 metres) at each match.

    When fewer than ``c["retry_below"]`` matches have depth, a second detector
    (``c["retry"]``: "sift" or "orb_dense") runs too and the two sets are pooled (a match
    found by both counts once): low-texture frames keep what each detector finds. Returns
    (Matches, depth N float32 with NaN, info dict of counts).
    """
    args = (c["ratio"], c["ransac"], c["ransac_px"], c["fill_min_matches"], c["unique"])
    m = match_features(g1, g2, c["detector"], c["n_features"], *args)
    z = sample_depth(rs_depth, m.rs, c["edge_jump"])
    info = {
        "keypoints": m.n_keypoints,
        "matches_ratio": m.n_ratio,
        "matches_ransac": m.n_ransac,
    }
    n_good = int(np.sum(np.isfinite(z) & (z > 0)))
    if c["retry"] and n_good < c["retry_below"]:
        m2 = match_features(g1, g2, c["retry"], 5000 if c["retry"] == "orb_dense" else 0, *args)
        z2 = sample_depth(rs_depth, m2.rs, c["edge_jump"])
        mono, rs = np.concatenate([m.mono, m2.mono]), np.concatenate([m.rs, m2.rs])
        zz = np.concatenate([z, z2])
        key = np.round(np.column_stack([mono, rs])).astype(np.int32)
        _, first = np.unique(key, axis=0, return_index=True)
        keep = np.sort(first)
        m = Matches(mono[keep], rs[keep], m.n_keypoints, m.n_ratio + m2.n_ratio, len(keep))
        z = zz[keep]
        info["retry"] = {"detector": c["retry"], "matches": m2.n_ransac, "before": n_good}
    info["matches_with_depth"] = int(np.sum(np.isfinite(z) & (z > 0)))
    return m, z, info


def working_size(mono_size, rs_size, scale: float = 1.0, keep_aspect: bool = True):
    """The size (w, h) at which the mono image is matched: the RealSense colour size times
    ``scale``; with ``keep_aspect`` the mono's own aspect ratio at the same pixel count, else an
    aspect ratio that differs by over 2% is refused (stretching would distort the matches)."""
    (W, H), (w, h) = mono_size, rs_size
    if keep_aspect:
        s = scale * np.sqrt(w * h / (W * H))
        return max(16, round(W * s)), max(16, round(H * s))
    if abs((W / H) / (w / h) - 1) > 0.02:
        raise RigkitError(
            f"the mono image ({W}x{H}) and the RealSense colour image ({w}x{h}) have different "
            "aspect ratios; the paper preset needs equal ones (use --preset robust)"
        )
    return max(16, round(w * scale)), max(16, round(h * scale))
