"""Run every method on one frame and compare them: shared by `rigkit demo`, the comparison
example (examples/compare_methods.py) and the benchmarks.

A Middlebury pair becomes a mono + RealSense rig: the left view is the mono camera at full size,
and the right view plays the RealSense, its colour downsampled (default half size) and its depth
taken from the right view's ground truth, optionally through the RealSense-like degradation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from .datasets import StereoScene
from .errors import RigkitError
from .rig import Rig
from .synthetic import degrade_depth


@dataclass
class RigFrame:
    """One frame of a mono + RealSense rig with ground truth for the mono camera.

    mono: H x W x 3 uint8; rs_color: h x w x 3 uint8; rs_depth: h x w float32 m (NaN unknown);
    gt: H x W float32 m; mask: H x W bool (pixels to score); rig: cameras mono / realsense.
    """

    name: str
    mono: np.ndarray
    rs_color: np.ndarray
    rs_depth: np.ndarray
    gt: np.ndarray
    mask: np.ndarray
    rig: Rig
    scene: StereoScene | None = None
    meta: dict = field(default_factory=dict)


def realsense_view(
    scene: StereoScene, scale: float = 0.5, degrade: bool = False, seed: int = 0
) -> RigFrame:
    """Turn a rectified pair into a mono + RealSense frame (see the module docstring).

    The RealSense depth is the right view's ground truth sampled at the pixel centres of the
    downsampled grid (nearest: never blend across an edge). ``degrade`` adds noise, quantisation
    and holes (:func:`rigkit.synthetic.degrade_depth`). The mask is every left pixel with
    ground truth: pixels the RealSense cannot see (occluded) count too, because a user needs
    depth there as well; a method that leaves them empty pays for it in coverage.
    """
    h, w = scene.depth_right.shape
    rw, rh = max(1, round(w * scale)), max(1, round(h * scale))
    rs_cam = scene.rig["right"].scaled(rw, rh)
    rs_color = cv2.resize(scene.right, (rw, rh), interpolation=cv2.INTER_AREA)
    # the centre of small pixel u sits at full-size (u + 0.5) / scale - 0.5
    xs = np.clip(np.round((np.arange(rw) + 0.5) * w / rw - 0.5), 0, w - 1).astype(int)
    ys = np.clip(np.round((np.arange(rh) + 0.5) * h / rh - 0.5), 0, h - 1).astype(int)
    rs_depth = scene.depth_right[np.ix_(ys, xs)].astype(np.float32)
    if degrade:
        rs_depth = degrade_depth(rs_depth, seed=seed)
    T = scene.rig.transform("left", "right")
    rig = Rig(
        {"mono": scene.rig["left"], "realsense": rs_cam},
        {"realsense": (T[:3, :3], T[:3, 3])},
        reference="mono",
    )
    gt = scene.depth_left
    mask = np.isfinite(gt)
    return RigFrame(
        scene.name,
        scene.left,
        rs_color,
        rs_depth,
        gt,
        mask,
        rig,
        scene,
        {"scale": scale, "degrade": degrade, "seed": seed},
    )


# method label -> (FITTERS name, options)
METHODS = {
    "reproject": ("reproject", {}),
    "reproject-fill": ("reproject", {"fill": True}),
    "feature-paper": ("feature", {"preset": "paper"}),
    "feature-robust": ("feature", {"preset": "robust"}),
    # self-calibrated from this one frame, given only the RealSense intrinsics (SELF_CALIBRATING)
    "auto": ("auto", {}),
}
# methods that get only the RealSense camera of the rig: they solve the rest themselves
SELF_CALIBRATING = ("auto",)


def run_fitters(frame: RigFrame, methods: dict | None = None, warm_up: bool = True) -> dict:
    """Run each method on the frame: label -> {"depth", "support", "seconds", "info"}.

    ``warm_up`` runs each method once untimed first, so "seconds" excludes one-off costs
    (loading the JIT-compiled rasteriser, OpenCV's thread pool)."""
    from .fit import FITTERS

    out = {}
    for label, (name, options) in (methods or METHODS).items():
        fitter = FITTERS[name](**options)
        rig = frame.rig
        if name in SELF_CALIBRATING:
            rig = Rig({"realsense": frame.rig["realsense"]})
        t0 = time.perf_counter()
        try:
            if warm_up:
                fitter.fit(frame.mono, frame.rs_color, frame.rs_depth, rig)
                t0 = time.perf_counter()
            res = fitter.fit(frame.mono, frame.rs_color, frame.rs_depth, rig)
        except RigkitError as exc:  # a self-calibration may refuse a frame: no depth, say why
            res = _refused(frame.mono.shape[:2], exc, fitter.conf)
        out[label] = {
            "depth": res.depth,
            "support": res.support,
            "seconds": time.perf_counter() - t0,
            "info": res.info,
        }
    return out


def _refused(shape, exc, conf: dict):
    """An all-unknown result for a method that refused the frame (``info["refused"]``), in the
    shared info schema."""
    from .fit.base import DepthResult, Support, support_counts

    support = np.full(shape, Support.UNKNOWN, np.uint8)
    info = {"refused": str(exc), "timings": {"total": 0.0}, "counts": support_counts(support)}
    return DepthResult(np.full(shape, np.nan, np.float32), support, {**info, "conf": dict(conf)})


def stereo_depth(scene, preset: str = "balanced") -> tuple[np.ndarray, float]:
    """Depth on the left grid from the rectified pair (rigkit.stereo); returns (depth, seconds)."""
    from .stereo import StereoPipeline

    # the data set's published disparity range, as Middlebury evaluations use it
    pipe = StereoPipeline(
        scene.rig,
        "left",
        "right",
        rectified=True,
        preset=preset,
        options={"min_disparity": 0, "num_disparities": scene.ndisp},
    )
    t0 = time.perf_counter()
    frame = pipe.process(scene.left, scene.right)
    return frame.depth, time.perf_counter() - t0
