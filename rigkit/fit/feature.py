"""The calibration-free ``feature`` method: depth for the mono camera from feature matches.

Preset ``paper`` follows section 2.2 of the paper (Steps 1-4): resize the mono image to the
RealSense colour resolution, SLIC superpixels of it, match features (ratio test + RANSAC on a
fundamental matrix), put the RealSense depth at each match into a sparse map, fill every
superpixel with the mean of its matches (nothing where it has none) and enlarge to full size.

Preset ``robust`` (the default) keeps only the changes that measured better on the Middlebury
transfer benchmark (docs/feature.md has the ablation). Its key step still needs no calibration:
the matches, with their RealSense depths, determine a 3 x 4 projective mapping from RealSense
pixels + depth to mono pixels (``rigkit.transfer.resect``), so *every* RealSense depth pixel
is carried across with a z-buffer, not only the matched ones. Holes (occlusions, missing
RealSense depth) are filled from the background side along the baseline, then per superpixel;
depth edges are enlarged guided by the mono image (``feature_upsample``). A flat scene falls
back to a homography. Low-texture frames (under 70 matches with depth) get a second, SIFT pass
pooled with ORB's; when nothing transfers, the matches fill the paper's superpixels. Below 8
matches (a blank wall) the result is all unknown with a warning: this method never makes up
depth it did not see.
"""

from __future__ import annotations

import logging
import time

import cv2
import numpy as np

from .. import _check
from ..errors import RigkitError
from ..matching import corroborated_depth, matches_with_depth, resize_to, working_size
from ..transfer import photo_cost, plane_transfer, resect_candidates, transfer_depth
from ..viz import feature_preview
from . import _superpixel as sp
from . import register
from .base import DepthResult, FitterBase, Support, support_counts
from .feature_fill import (
    background_fill,
    fill_cracks,
    fill_superpixels,
    median_denoise,
    nearest_in_superpixel,
)
from .feature_options import FALLBACKS, OPTIONS, PRESETS, ROBUST
from .feature_upsample import upsample_edges

log = logging.getLogger("rigkit.fit.feature")


@register("feature")
class FeatureFitter(FitterBase):
    """Calibration-free depth transfer by feature matching and superpixels (see module doc).

    fit(mono H x W x 3 uint8 BGR, rs_color h x w x 3 uint8 BGR, rs_depth h x w float32 metres
    NaN unknown, rig ignored) -> DepthResult at H x W; support OBSERVED where a match (paper) or
    a carried RealSense pixel (robust) gave the depth, FILLED where a superpixel did, else
    UNKNOWN. ``info`` holds counts, per-stage timings (s) and ``diagnostics`` for the preview.
    """

    options = OPTIONS  # every key, its type, range and help: feature_options.py
    default_conf = {**ROBUST, "preset": "robust"}
    presets = PRESETS
    needs_color = True

    def fit(self, mono, rs_color, rs_depth, rig=None) -> DepthResult:
        c = self.conf
        mono = _check.bgr(mono, "mono")
        if rs_color is None:
            raise RigkitError("method 'feature' needs the RealSense colour image")
        rs_color = _check.bgr(rs_color, "rs_color")
        rs_depth = _check.depth(rs_depth, "rs_depth", (rs_color.shape[1], rs_color.shape[0]))
        H, W = mono.shape[:2]
        t = {}
        t0 = time.perf_counter()
        # a depth its neighbours do not corroborate goes before it is matched or carried: the
        # z-buffer, the background fill and a superpixel mean would each spread it
        n_known = int(np.count_nonzero(np.isfinite(rs_depth)))
        rs_depth, n_fixed = corroborated_depth(
            rs_depth, c["outlier_test"], c["outlier_tol"], c["outlier_agree"], c["max_depth"]
        )
        t["outliers"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ww, wh = working_size((W, H), rs_color.shape[1::-1], c["work_scale"], c["keep_aspect"])
        interp = {"linear": cv2.INTER_LINEAR, "area": cv2.INTER_AREA}.get(c["resize"])
        small = resize_to(mono, (ww, wh), fast=c["resize"] == "fast", interp=interp)
        g1 = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
        g2 = cv2.cvtColor(rs_color, cv2.COLOR_BGR2GRAY)
        t["resize"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        m, z, info = matches_with_depth(g1, g2, rs_depth, c)
        good = np.isfinite(z) & (z > 0)
        t["match"] = time.perf_counter() - t0
        info.update(conf=dict(c), working_size=(ww, wh), timings=t, depth_outliers=n_fixed)
        if n_fixed > 0.05 * max(n_known, 1):
            log.warning(
                "feature: %d of %d RealSense depth pixels (%.0f%%) were beyond max_depth (%s m) "
                "or not corroborated by their neighbours (outlier_test %s): not carried",
                n_fixed,
                n_known,
                100 * n_fixed / n_known,
                c["max_depth"],
                c["outlier_test"],
            )
        if good.sum() < c["fill_min_matches"]:
            log.warning(
                "feature: only %d usable matches (need %d): the images share too little texture; "
                "the result is all unknown",
                int(good.sum()),
                c["fill_min_matches"],
            )
            info["diagnostics"] = {"mono_small": small, "mono_pts": m.mono, "rs_pts": m.rs}
            return _unknown((W, H), info)

        t0 = time.perf_counter()
        mp = m.mono[good]
        xi = np.clip(np.round(mp[:, 0]).astype(np.int64), 0, ww - 1)
        yi = np.clip(np.round(mp[:, 1]).astype(np.int64), 0, wh - 1)
        idx, zs = yi * ww + xi, z[good]
        observed = np.zeros((wh, ww), bool)
        observed.ravel()[idx] = True
        dense, res = None, None
        if c["transfer"] == "projective" and good.sum() >= c["min_matches"]:
            cands = resect_candidates(
                m.mono[good],
                m.rs[good],
                z[good],
                c["transfer_px"],
                min_inliers=max(c["min_matches"], c["resect_min_inliers"]),
            )
            res = cands[0] if cands else None
            if c["photo_check"] and len(cands) > 1:
                costs = [photo_cost(r.P, rs_depth, g2, g1) for r in cands]
                res = cands[int(np.argmin(costs))]
                info["resection_candidates"] = len(cands)
        if c["transfer"] == "projective":
            if res is None:
                dense = plane_transfer(m.mono[good], m.rs[good], rs_depth, (ww, wh), c)
                info["transfer_model"] = "homography" if dense is not None else "none"
                if dense is None:
                    log.warning(
                        "feature: the matches fit neither a camera nor a plane; falling back to "
                        "the superpixel fill of the matches"
                    )
            else:
                info["transfer_model"] = "projective"
                dense = fill_cracks(transfer_depth(res.P, rs_depth, (ww, wh)))
                if c["denoise"]:
                    dense = median_denoise(dense, c["denoise"])
                info["resection_inliers"] = int(res.inliers.sum())
                info["resection_rms_px"] = res.rms
        if dense is not None:
            observed = np.isfinite(dense)
            # superpixel statistics need no more than ~50k samples: take every k-th pixel
            idx = np.flatnonzero(observed)[:: max(1, int(observed.sum()) // 50000)]
            zs = dense.ravel()[idx]
        t["transfer"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        # without a transfer the matches alone fill superpixels: with few matches (the reason
        # there is no transfer) the paper's few large superpixels cover far more than ours
        fc = c if dense is not None or not c["fallback"] else {**c, **FALLBACKS[c["fallback"]]}
        if fc is not c:
            info["transfer_model"] = f"superpixels ({c['fallback']})"
        labels, n = sp.slic(
            small,
            fc["superpixels"],
            fc["slic_algorithm"],
            fc["slic_iterations"],
            scale=fc["slic_scale"],
        )
        t["superpixels"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        filled = fill_superpixels(labels, n, idx, zs, small, fc)
        if dense is not None:
            if c["hole_fill"] == "nearest":
                filled = nearest_in_superpixel(dense, labels, filled)
            elif c["hole_fill"] == "background" and res is not None:
                e = res.P[:, 3]  # the RealSense centre seen from the mono camera: the epipole
                along_x = abs(e[0] - e[2] * ww / 2) * wh >= abs(e[1] - e[2] * wh / 2) * ww
                filled = background_fill(dense, filled, along_x, c["max_gap"])
            work = np.where(observed, dense, filled)
        else:
            work = filled
        if not c["fill"]:
            work = np.where(observed, work, np.float32(np.nan))
        support = np.full((wh, ww), Support.UNKNOWN, np.uint8)
        support[np.isfinite(work)] = Support.FILLED
        support[observed & np.isfinite(work)] = Support.OBSERVED
        t["fill"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        if c["upsample"] == "edge":
            # edges are refined up to twice the working size; beyond that nearest neighbour:
            # re-deciding millions of full-size pixels would cost more than all else together
            guide = mono
            if W * H > 6 * ww * wh:  # (more than ~2.5x per side)
                guide = cv2.resize(mono, (2 * ww, 2 * wh), interpolation=cv2.INTER_LINEAR)
            depth, support = upsample_edges(work, support, small, guide)
            if guide is not mono:
                depth = cv2.resize(depth, (W, H), interpolation=cv2.INTER_NEAREST)
                support = cv2.resize(support, (W, H), interpolation=cv2.INTER_NEAREST)
        else:
            depth = cv2.resize(work, (W, H), interpolation=cv2.INTER_NEAREST)
            support = cv2.resize(support, (W, H), interpolation=cv2.INTER_NEAREST)
        t["upsample"] = time.perf_counter() - t0
        t["total"] = sum(t.values())
        info["counts"] = support_counts(support)
        info["diagnostics"] = {
            "mono_small": small,
            "mono_pts": m.mono,
            "rs_pts": m.rs,
            "labels": labels,
            "depth_small": work,
        }
        return DepthResult(depth, support, info)

    def preview(self, result, mono, rs_color, rs_depth) -> np.ndarray:
        """Figure 5 of the paper in one picture: matches | superpixels | result | RealSense
        depth, captioned, with the depth colour bar (metres) under them (H x W x 3 uint8)."""
        return feature_preview(
            result.depth, result.info.get("diagnostics", {}), mono, rs_color, rs_depth
        )


def _unknown(size, info) -> DepthResult:
    W, H = size
    info["timings"]["total"] = sum(info["timings"].values())
    support = np.full((H, W), Support.UNKNOWN, np.uint8)
    info["counts"] = support_counts(support)
    return DepthResult(np.full((H, W), np.nan, np.float32), support, info)
