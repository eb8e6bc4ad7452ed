"""Self-calibration: a calibrated mono + RealSense rig from ordinary frames, without a board.

Each frame pairs mono pixels with RealSense 3-D points: features matched between the mono image
and the RealSense colour image (``rigkit.matching``, shared with the ``feature``
method), the colour-aligned depth at each match back-projected through the RealSense
intrinsics. The rig is rigid, so one model explains every frame:

1. per frame, a RANSAC drops wrong matches and points whose depth belongs to another surface;
2. the survivors of all frames are thinned by mono image cell and depth bin, so that a static
   scene seen in many frames does not dominate, and more views of more depths add information;
3. a global RANSAC (``solvePnPRansac`` with known mono intrinsics; a DLT of P = K [R | t] and its
   RQ decomposition without) starts SciPy ``least_squares`` with a robust loss and per-point
   weights from the RealSense depth noise (~ z^2) over the pose, and with unknown intrinsics
   fx, fy, cx, cy, k1, k2 (p1, p2, k3 when the data support them) jointly;
4. a jackknife over blocks of points (frame x image cell) gives the standard deviations.

Every degenerate case is refused in one sentence (``SelfCalError``). docs/selfcal.md has the
method, its refusals and its measured accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from ..rig import Rig
from . import selfcal_solve as so
from .selfcal_points import Points, SelfCalError, check_geometry, collect, thin

DEFAULTS = {
    "detector": "sift",  # sub-pixel keypoints; ORB's sit on its pyramid's integer grid
    "n_features": 0,
    "retry": "orb",  # frames where the detector finds few matches get this one's too
    "retry_below": 100,
    "ratio": 0.8,
    "work_scale": 1.0,  # mono matched at the RealSense pixel count times this, squared
    "edge_jump": 0.03,  # drop matches whose depth neighbourhood spans a 3% jump (an outline)
    # ... or holds unknown depth, in a frame that keeps retry_below matches without those: the
    # RealSense's band of holes beside an edge hides the jump (docs/selfcal.md, method step 1)
    "edge_holes": True,
    "frame_px": 4.0,  # per-frame RANSAC threshold, full-size mono pixels (known intrinsics)
    "frame_share": 0.01,  # ... and as a share of the mono width without them (lens distortion)
    "cells": (16, 10),  # thinning grid over the mono image
    "depth_bins": 16,  # log-spaced from 0.2 to 20 m
    "per_bin": 6,  # points kept per (cell, depth bin) over all frames
    "min_points": 30,
    "max_rms_px": 4.0,
    "min_inlier_share": 0.3,
    "planar_share": 0.9,  # refuse when this share of the points lies on one plane
    "min_depth_ratio": 1.5,  # unknown intrinsics: 90th / 10th depth percentile at least this
    "narrow_depth": "hold_tz",  # below it: hold t_z at 0 ("hold_tz") or "refuse"
    "max_fx_std": 0.02,  # unknown intrinsics: refuse when fx is known worse than 2%
    # refuse when the rig carries the depth into the mono camera only to worse than this
    # (1 sigma, relative, RMS over the points); None: no limit (auto sets 2%)
    "max_depth_std": None,
    "max_effect_px": 3.0,  # fix a parameter whose uncertainty moves the corner more than this
    "sigma_px": 1.0,  # matching noise before it is measured from the residuals
    "depth_noise_at_1m": 0.0024,  # D415 depth standard deviation at 1 m (m), grows as z^2
    "uncertainty": "jackknife",  # or "sandwich", "bootstrap" (selfcal_boot; docs/selfcal.md)
    "bootstrap": 40,
    "block_cells": 0,  # blocks: frame x (n x n) image cells; 0: n for >= 25 blocks
    "seed": 0,
}


@dataclass
class SelfCal:
    """The result. rig: cameras mono (reference) and realsense; mode "known" or "unknown" mono
    intrinsics; rms_px: inlier RMS reprojection error; n_points / n_frames used; per_frame:
    points kept per frame; sigma: standard deviations (rotation_deg, translation_mm: RMS
    lengths of the 3-D errors, translation_mm_xyz per axis, fx_pct, px_at_1m / 3m / 10m: RMS
    lengths of the 2-D errors; docs/selfcal.md); fixed: parameter -> why it was held; drift:
    against a start rig, or None."""

    rig: Rig
    mode: str
    rms_px: float
    n_points: int
    n_frames: int
    per_frame: list
    sigma: dict
    fixed: dict = field(default_factory=dict)
    drift: dict | None = None
    free: list = field(default_factory=list)

    def summary(self) -> dict:
        """Plain-YAML summary for the rig file and the report."""
        return {
            "method": "rigkit selfcal",
            "mono_intrinsics": self.mode,
            "rms_px": round(self.rms_px, 4),
            "points": self.n_points,
            "frames": self.n_frames,
            "points_per_frame": [int(n) for n in self.per_frame],
            "solved_for": list(self.free),
            "fixed": dict(self.fixed),
            "sigma": {k: _round(v) for k, v in self.sigma.items()},
            **({"drift": self.drift} if self.drift is not None else {}),
        }


def _round(v):
    if isinstance(v, dict):  # the jackknife's degrees of freedom per quantity
        return {k: _round(a) for k, a in v.items()}
    return [round(float(a), 6) for a in v] if isinstance(v, list) else round(float(v), 6)


def self_calibrate(
    frames,
    rs_cam: Camera,
    mono_size: tuple[int, int],
    mono_cam: Camera | None = None,
    start: Rig | None = None,
    conf: dict | None = None,
) -> SelfCal:
    """Solve the rig from frames.

    frames: iterable of (mono H x W x 3 uint8 BGR, rs_color h x w x 3 uint8 BGR, rs_depth h x w
    float32 metres NaN unknown, aligned to rs_color). rs_cam: the RealSense colour camera
    (w x h). mono_size: (W, H). mono_cam: known mono intrinsics, or None to solve for them.
    start: a calibrated rig (cameras mono, realsense) to start from and to measure the drift
    against; its mono camera counts as known intrinsics unless ``mono_cam`` is given.
    conf: options over DEFAULTS. Raises SelfCalError (one sentence) when the frames do not
    determine the rig.
    """
    c = {**DEFAULTS, **(conf or {})}
    unknown_keys = sorted(set(c) - set(DEFAULTS))
    if unknown_keys:
        raise RigkitError(f"unknown selfcal option(s) {', '.join(unknown_keys)}")
    if c["uncertainty"] not in ("jackknife", "sandwich", "bootstrap"):
        raise RigkitError(
            "selfcal option uncertainty must be jackknife, sandwich or bootstrap, got "
            f"{c['uncertainty']!r}"
        )
    W, H = mono_size
    if start is not None and mono_cam is None:
        mono_cam = start["mono"]
    frames = [_check_frame(i, f, rs_cam, (W, H)) for i, f in enumerate(frames)]
    if not frames:
        raise SelfCalError("no frames were given")
    if mono_cam is not None and mono_cam.size != (W, H):
        raise SelfCalError(
            f"the mono intrinsics are for {mono_cam.width}x{mono_cam.height} but the mono "
            f"images are {W}x{H}"
        )
    known = mono_cam is not None
    rng = np.random.default_rng(c["seed"])
    pts, per_frame = collect(frames, rs_cam, (W, H), c, mono_cam)
    if len(pts) < c["min_points"]:
        raise SelfCalError(
            f"only {len(pts)} matched points with depth survived in {len(frames)} frame(s) "
            f"(need {c['min_points']}): the mono and RealSense images share too little texture, "
            "or the RealSense has no depth where they match"
        )
    pts = thin(pts, (W, H), c, rng)
    hold_tz = check_geometry(pts.X, c, known, rng)
    x, free, inl = _initial(pts, mono_cam, (W, H), c)
    fixed = {}
    if hold_tz:
        x[5], free[5], fixed["tz"] = 0.0, False, hold_tz
    x, inl, sig = _refine_loop(x, free, pts, inl, c)
    if not known:
        x, free, inl, sig, more = _select_model(x, free, pts, inl, sig, (W, H), c)
        fixed.update(more)
    if inl.sum() < c["min_points"]:
        # the count before the fit is not enough: a few points can agree on a wrong camera
        # (one blurred frame: 27 of them put fx 13% off with a sigma of 1.8%)
        raise SelfCalError(
            f"only {int(inl.sum())} matched points fit one rig (need {c['min_points']}): the "
            "frames share too little texture; show more frames, or frames with more texture"
        )
    e = so.errors(x, pts.X, pts.uv)
    rms = float(np.sqrt(np.mean(e[inl] ** 2)))
    if rms > c["max_rms_px"]:
        raise SelfCalError(
            f"the matches do not fit one rigid rig (RMS {rms:.1f} px over {int(inl.sum())} "
            "points): did the mount move between frames, or are the frames mismatched?"
        )
    from .selfcal_boot import drift, uncertainty

    sigma = uncertainty(x, free, pts.take(inl), sig[inl], c, rng, (W, H))
    if not known and sigma["fx_pct"] > 100 * c["max_fx_std"]:
        raise SelfCalError(
            f"the frames determine the mono focal length only to {sigma['fx_pct']:.1f}% "
            f"(need {100 * c['max_fx_std']:.0f}%): show more frames with near and far things, or "
            "give the mono intrinsics (--intrinsics mono=FILE)"
        )
    if c["max_depth_std"] is not None and sigma["depth_pct"] > 100 * c["max_depth_std"]:
        # a few clustered matches can agree on a wrong camera whose fit looks fine (books,
        # strongly blurred, degraded depth: 34-36 points, RMS 2.2-2.5 px): its translation
        # is so uncertain that the depth it carries is too (docs/selfcal.md)
        raise SelfCalError(
            f"the frames determine the rig only well enough to carry depth to within "
            f"{sigma['depth_pct']:.1f}% (1 sigma; need {100 * c['max_depth_std']:g}%) from "
            f"{int(inl.sum())} matched points: show more frames, or frames with more texture"
        )
    R, t, K, dist = so.unpack(x)
    mono_out = mono_cam if known else Camera(W, H, K, dist if np.any(dist) else [])
    rig = Rig({"mono": mono_out, "realsense": rs_cam}, {"realsense": (R.T, -R.T @ t)}, "mono")
    kept = np.bincount(pts.frame[inl], minlength=len(frames))
    res = SelfCal(
        rig,
        "known" if known else "unknown",
        rms,
        int(inl.sum()),
        len(frames),
        kept.tolist(),
        sigma,
        fixed,
        None,
        [so.NAMES[i] for i in np.flatnonzero(free)],
    )
    if start is not None:
        res.drift = drift(start, rig, sigma)
    res.rig.extra["selfcal"] = res.summary()
    return res


def _check_frame(i, f, rs_cam: Camera, mono_size):
    from .. import _check

    try:
        mono, color, depth = f
    except (TypeError, ValueError):
        raise RigkitError(f"frame {i} must be (mono, rs_color, rs_depth)") from None
    mono = _check.bgr(mono, "mono")
    color = _check.bgr(color, "rs_color")
    depth = _check.depth(depth, "rs_depth", rs_cam.size)
    if color.shape[:2] != depth.shape:
        raise RigkitError(
            f"frame {i}: the RealSense colour image is {color.shape[1]}x{color.shape[0]} but its "
            f"depth is {depth.shape[1]}x{depth.shape[0]}; the depth must be aligned to colour"
        )
    if mono.shape[1::-1] != tuple(mono_size):
        raise RigkitError(
            f"frame {i}: the mono image is {mono.shape[1]}x{mono.shape[0]}, the others "
            f"{mono_size[0]}x{mono_size[1]}"
        )
    if not np.isfinite(depth).any():
        raise SelfCalError(f"frame {i} holds no valid depth (every pixel is 0 or unknown)")
    return mono, color, depth


def _initial(pts: Points, mono_cam, size, c):
    """Global RANSAC: (parameters, free mask, inlier mask)."""
    if mono_cam is not None:
        K, dist = mono_cam.K, mono_cam.dist
        # the global RANSAC even with a start rig: a drifted mount is exactly what it checks
        found = so.pnp_ransac(pts.X, pts.uv, mono_cam, c["frame_px"], 1000)
        if found is None:
            raise SelfCalError("no rig pose fits the matched points (RANSAC found none)")
        x = so.pack(found[0], found[1], K, dist)
        if np.any(np.asarray(mono_cam.dist)[5:] != 0):
            raise SelfCalError(
                "mono intrinsics with more than 5 distortion terms are not supported"
            )
        thr, free = c["frame_px"], so.POSE.copy()
    else:
        init = so.dlt_init(pts.X, pts.uv, c["frame_share"] * size[0], seed=c["seed"])
        if init is None:
            raise SelfCalError(
                "no camera fits the matched points (they are too few, or nearly coplanar)"
            )
        x = init[0]
        thr = c["frame_share"] * size[0]
        free = so.POSE.copy()
        free[[so.NAMES.index(n) for n in so.INTRINSICS]] = True
    inl = so.errors(x, pts.X, pts.uv) < thr
    if inl.mean() < c["min_inlier_share"]:
        raise SelfCalError(
            f"only {100 * inl.mean():.0f}% of the matched points agree on one rig pose: are the "
            "frames from one rig, and the depth aligned to the RealSense colour image?"
        )
    return x, free, inl


def _refine_loop(x, free, pts: Points, inl, c, rounds: int = 3):
    """Robust refinement; after each round the matching noise is measured again from the
    inliers and the inliers re-chosen at 3.5 standard deviations."""
    sigma_px = c["sigma_px"]
    for _ in range(rounds):
        sig = so.sigmas(x, pts.X, sigma_px, c["depth_noise_at_1m"])
        x = so.refine(x, free, pts.X[inl], pts.uv[inl], sig[inl])
        e = so.errors(x, pts.X, pts.uv)
        sigma_px = max(0.1, so.robust_sigma(e[inl]))
        sig = so.sigmas(x, pts.X, sigma_px, c["depth_noise_at_1m"])
        new = e < 3.5 * 1.1774 * sig  # a 2-D error length: 3.5 sigma of each coordinate
        if np.array_equal(new, inl):
            break
        inl = new
    return x, inl, sig


def _select_model(x, free, pts: Points, inl, sig, size, c):
    """Fix the intrinsics the data cannot determine; add p1, p2 and k3 where they pay."""
    fixed = {}
    defaults = {"k1": 0.0, "k2": 0.0, "cx": (size[0] - 1) / 2, "cy": (size[1] - 1) / 2}
    for name in ("k2", "k1", "cx", "cy"):  # the weakest first
        cov = so.covariance(x, free, pts.X[inl], pts.uv[inl], sig[inl])
        eff = dict(
            zip(
                [so.NAMES[i] for i in np.flatnonzero(free)],
                so.corner_effect(x, free, cov, size),
                strict=True,
            )
        )
        if eff.get(name, 0) > c["max_effect_px"]:
            i = so.NAMES.index(name)
            free[i] = False
            x = x.copy()
            x[i] = defaults[name]
            fixed[name] = (
                f"held at {defaults[name]:g}: the data determine it only to "
                f"{eff[name]:.1f} px at the image corner"
            )
            x, inl, sig = _refine_loop(x, free, pts, inl, c)
    n = 2 * int(inl.sum())
    for group in (("p1", "p2"), ("k3",)):
        idx = [so.NAMES.index(g) for g in group]
        trial = free.copy()
        trial[idx] = True
        x1 = so.refine(x, trial, pts.X[inl], pts.uv[inl], sig[inl])
        r0 = np.sum((so.errors(x, pts.X[inl], pts.uv[inl]) / sig[inl]) ** 2)
        r1 = np.sum((so.errors(x1, pts.X[inl], pts.uv[inl]) / sig[inl]) ** 2)
        cov = so.covariance(x1, trial, pts.X[inl], pts.uv[inl], sig[inl])
        eff = so.corner_effect(x1, trial, cov, size)[-len(idx) :]
        # BIC: a parameter must buy more than ln(n) of chi-square, and be pinned below 1 px
        if n * np.log(r1 / r0) + len(idx) * np.log(n) < 0 and np.all(eff < 1.0):
            x, free = x1, trial
        else:
            for g in group:
                fixed[g] = "held at 0: the data do not support it (BIC)"
    x, inl, sig = _refine_loop(x, free, pts, inl, c)
    return x, free, inl, sig, fixed
