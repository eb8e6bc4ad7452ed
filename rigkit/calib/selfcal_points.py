"""Correspondences for self-calibration: matching, the per-frame RANSAC, thinning and the
geometry checks (see ``rigkit.calib.selfcal``)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from . import selfcal_solve as so


class SelfCalError(RigkitError):
    """Self-calibration refused: the frames do not determine the rig (one sentence why)."""


@dataclass
class Points:
    """Pooled correspondences. uv: N x 2 float64 full-size mono pixels; X: N x 3 float64 metres
    in the RealSense colour frame; frame: N int frame index."""

    uv: np.ndarray
    X: np.ndarray
    frame: np.ndarray

    def take(self, m) -> Points:
        return Points(self.uv[m], self.X[m], self.frame[m])

    def __len__(self) -> int:
        return len(self.uv)


def frame_points(mono, rs_color, rs_depth, rs_cam: Camera, conf: dict):
    """Matches of one frame: (mono pixels N x 2 at full size, RealSense 3-D points N x 3 m).

    mono H x W x 3 uint8; rs_color h x w x 3 uint8; rs_depth h x w float32 metres (NaN unknown)
    aligned to rs_color, whose camera is ``rs_cam``.
    """
    from ..matching import match_features, resize_to, sample_depth, working_size

    H, W = mono.shape[:2]
    ww, wh = working_size((W, H), rs_color.shape[1::-1], conf["work_scale"], True)
    if ww > W:  # never enlarge the mono image
        ww, wh = W, H
    small = resize_to(mono, (ww, wh), fast=True)
    g1 = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    g2 = cv2.cvtColor(rs_color, cv2.COLOR_BGR2GRAY)
    mono_pts, rs_pts, beside = [], [], []
    for det in (conf["detector"], conf["retry"]):
        n = conf["n_features"] if det == conf["detector"] else 0
        m = match_features(g1, g2, det, n or (2000 if det == "orb" else 0), conf["ratio"])
        # the shared matcher's SIFT upscales precisely: its keypoints carry no offset (without
        # that, a 0.25 px one turned the synthetic rigs by about 0.003 degrees)
        z = sample_depth(rs_depth, m.rs, conf["edge_jump"])
        ok = np.isfinite(z) & (z > 0)
        mono_pts.append(m.mono[ok])
        rs_pts.append(np.column_stack([m.rs[ok], z[ok]]))
        beside.append(np.isnan(sample_depth(rs_depth, m.rs[ok], conf["edge_jump"], 2, True)))
        if det is None or ok.sum() >= conf["retry_below"] or conf["retry"] is None:
            break
    mp, rz, near_hole = np.concatenate(mono_pts), np.concatenate(rs_pts), np.concatenate(beside)
    key = np.round(np.column_stack([mp, rz[:, :2]])).astype(np.int32)
    first = np.sort(np.unique(key, axis=0, return_index=True)[1])
    mp, rz, near_hole = mp[first], rz[first], near_hole[first]  # found by both: counts once
    if conf["edge_holes"] and np.sum(~near_hole) >= conf["retry_below"]:
        # a match beside unknown depth may sit next to an edge that the RealSense's band of
        # holes hides from the range test: its keypoint mixes both surfaces, which shifts it
        # along the baseline by the parallax (a bias every frame shares, which no resampling
        # of blocks sees: docs/selfcal.md). A frame with few matches keeps them: its sigma
        # is far larger than that bias, and without them it may not calibrate at all
        mp, rz = mp[~near_hole], rz[~near_hole]
    # working pixel centres onto full-size ones: (u + 0.5) * W / ww - 0.5
    uv = (mp.astype(np.float64) + 0.5) * [W / ww, H / wh] - 0.5
    X = rs_cam.backproject(rz[:, :2].astype(np.float64), rz[:, 2])
    return uv, X


def thin(pts: Points, size, conf, rng) -> Points:
    """At most ``per_bin`` points per (mono image cell, log-depth bin) over all frames."""
    W, H = size
    gx, gy = conf["cells"]
    cx = np.clip((pts.uv[:, 0] / W * gx).astype(int), 0, gx - 1)
    cy = np.clip((pts.uv[:, 1] / H * gy).astype(int), 0, gy - 1)
    nb = conf["depth_bins"]
    zb = np.clip((np.log(pts.X[:, 2] / 0.2) / np.log(100.0) * nb).astype(int), 0, nb - 1)
    key = (cy * gx + cx) * nb + zb
    order = rng.permutation(len(key))
    k = key[order]
    srt = np.argsort(k, kind="stable")
    ks = k[srt]
    start = np.r_[0, np.flatnonzero(np.diff(ks)) + 1]
    rank = np.arange(len(ks)) - np.repeat(start, np.diff(np.r_[start, len(ks)]))
    keep = np.sort(order[srt[rank < conf["per_bin"]]])
    return pts.take(keep)


def check_geometry(X: np.ndarray, conf: dict, known: bool, rng) -> str | None:
    """Refuse point sets that cannot determine the rig: all on one plane, and (without the mono
    intrinsics) too little depth range to tell the focal length from the distance. A depth
    range between 1.1 and ``min_depth_ratio`` (90th / 10th percentile) holds t_z at 0 instead
    when ``narrow_depth`` is "hold_tz": returns why, else None."""
    n = len(X)
    noise = conf["depth_noise_at_1m"] * X[:, 2] ** 2 + 0.005
    best = 0.0
    for _ in range(200):  # RANSAC plane
        a, b, c = X[rng.choice(n, 3, replace=False)]
        nrm = np.cross(b - a, c - a)
        if np.linalg.norm(nrm) < 1e-9:
            continue
        nrm /= np.linalg.norm(nrm)
        best = max(best, float(np.mean(np.abs((X - a) @ nrm) < 3 * noise)))
    if best >= conf["planar_share"]:
        raise SelfCalError(
            f"{100 * best:.0f}% of the matched points lie on one plane: a plane cannot tell the "
            "RealSense's rotation from its offset; show a scene with things at several depths"
        )
    if not known:
        lo, hi = np.percentile(X[:, 2], [10, 90])
        if hi / lo < conf["min_depth_ratio"]:
            if conf["narrow_depth"] == "refuse" or hi / lo < 1.1:
                raise SelfCalError(
                    f"the matched points span too little depth ({lo:.2f}-{hi:.2f} m) to "
                    "separate the mono focal length from the distance between the cameras; "
                    "show near and far things, or give the mono intrinsics (--intrinsics "
                    "mono=FILE)"
                )
            return (
                f"held at 0: the points span only {lo:.2f}-{hi:.2f} m of depth, too little to "
                "separate it from fx (the RealSense is taken to sit level with the mono lens)"
            )
    return None


def collect(frames, rs_cam: Camera, mono_size, conf, mono_cam: Camera | None):
    """Per-frame correspondences with a per-frame RANSAC; returns (Points, kept per frame).
    Frames are matched side by side on as many threads as OpenCV may use: SIFT's own
    parallelism keeps only about one of two cores busy."""
    from concurrent.futures import ThreadPoolExecutor

    def one(i, frame):
        uv, X = frame_points(*frame, rs_cam, conf)
        keep = np.zeros(len(uv), bool)
        if len(uv) >= 12:
            if mono_cam is not None:
                found = so.pnp_ransac(X, uv, mono_cam, conf["frame_px"], 500)
                if found is not None:
                    keep[found[2]] = True
            else:
                init = so.dlt_init(X, uv, conf["frame_share"] * mono_size[0], seed=conf["seed"])
                # no camera fits this frame alone (coplanar points, say): keep its points for
                # the global checks, which say why in one sentence
                keep = init[1] if init is not None else np.ones(len(uv), bool)
        return Points(uv[keep], X[keep], np.full(int(keep.sum()), i))

    workers = max(1, min(len(frames), cv2.getNumThreads()))
    if workers == 1:
        parts = [one(i, f) for i, f in enumerate(frames)]
    else:
        with ThreadPoolExecutor(workers) as pool:
            parts = list(pool.map(one, range(len(frames)), frames))
    per_frame = [len(p) for p in parts]
    pts = Points(
        np.concatenate([p.uv for p in parts]) if parts else np.zeros((0, 2)),
        np.concatenate([p.X for p in parts]) if parts else np.zeros((0, 3)),
        np.concatenate([p.frame for p in parts]) if parts else np.zeros(0, int),
    )
    return pts, per_frame
