"""``reproject``: the calibrated route. RealSense depth, z-buffered into the mono camera.

Each RealSense pixel is lifted with the RealSense intrinsics and distortion, moved with
``rig.transform("realsense", "mono")`` and projected with the mono camera's full OpenCV
distortion model (radial, tangential, rational, thin prism, tilt). The depth grid is rasterised
as triangles, two per cell of four neighbouring pixels, with ``1/z`` interpolated and the nearest
surface winning, so a denser mono camera gets no salt holes. A triangle whose corners differ in
depth by more than ``max_jump`` (relative) spans an occluding edge and is never drawn: the mono
pixels behind it stay unknown and are marked OCCLUDED. Pixels at the border of the known depth
splat their own footprint, so coverage reaches the half pixel beyond the outermost centres.
The output is the **mono camera's** z (rs.align writes the RealSense's z instead).

The engine is ``reproject_plan`` (a plan per camera pair and pose, and ``reproject_depth``); its
numba kernels live in ``_raster*.py``. docs/reproject.md gives the decisions and figures.
"""

from __future__ import annotations

import time

import numpy as np

from .. import _check
from ..errors import InputError, RigkitError
from ..options import Option, defaults
from ..rig import Rig
from . import register
from .base import DepthResult, FitterBase, support_counts
from .reproject_plan import (  # noqa: F401  (the engine's public names, re-exported)
    ReprojectPlan,
    default_threads,
    max_radius2,
    reproject_depth,
    source_rays,
)

OPTIONS: dict[str, Option] = {
    "max_jump": Option(
        0.05,
        "relative depth step between neighbouring RealSense pixels that cuts a surface",
        low=0,
        low_open=True,
    ),
    "threads": Option(0, "CPU threads (0: all this process may use, at most 8)", int, low=0),
    "fill": Option(False, "edge-aware hole filling guided by the mono image", bool),
    "fill_reach": Option(24, "how far (mono pixels) filling may reach", int, low=1),
    "fill_sigma": Option(
        16.0, "colour sensitivity of the filling (grey levels)", low=0, low_open=True
    ),
}


@register("reproject")
class ReprojectFitter(FitterBase):
    """Calibrated z-buffered reprojection of the RealSense depth into the mono camera.

    Options (``default_conf``): ``max_jump`` relative depth step between neighbouring RealSense
    pixels above which they belong to different surfaces (0.05 = 5 %: a surface slanted more than
    about 88.8° from the RealSense's view is cut); ``threads`` CPU threads (0: all this process
    may use, at most 8); ``fill`` edge-aware hole filling guided by the
    mono image (``rigkit.densify``); ``fill_reach`` how far (mono pixels) filling may reach;
    ``fill_sigma`` its colour sensitivity (grey levels).
    """

    options = OPTIONS
    default_conf = defaults(OPTIONS)
    needs_rig = True
    needs_color = False

    def __init__(self, **options):
        super().__init__(**options)  # checks every value against OPTIONS
        self._plan: ReprojectPlan | None = None  # kept: rays, scratch and threads cost each call

    def fit(self, mono, rs_color, rs_depth, rig: Rig | None = None) -> DepthResult:
        """Depth for the mono camera.

        mono: H x W x 3 uint8 BGR (H x W the rig's mono size; used only by ``fill``); rs_color:
        ignored (may be None); rs_depth: h x w float32 metres, NaN unknown, in the rig's
        ``realsense`` camera (aligned to the RealSense colour); rig: any two cameras through
        ``rig.pair(mono=..., realsense=...)`` (or cameras called ``mono`` and ``realsense``).
        Returns a DepthResult whose depth is the mono camera's z (H x W float32 metres, NaN
        unknown) and support the Support codes.
        """
        t0 = time.perf_counter()
        if rig is None:
            raise RigkitError("method 'reproject' needs a rig (make one with 'rigkit calibrate')")
        m, r = rig.role("mono"), rig.role("realsense")
        mono_cam, rs_cam = rig[m], rig[r]
        mono = _check.bgr(mono, "mono")
        if mono.shape[:2] != (mono_cam.height, mono_cam.width):
            raise InputError(
                f"mono is {mono.shape[1]}x{mono.shape[0]} but the rig's mono camera is "
                f"{mono_cam.width}x{mono_cam.height}"
            )
        rs_depth = _check.depth(rs_depth, "rs_depth", rs_cam.size)
        depth, support, counts = reproject_depth(rs_depth, self._plan_for(rig))
        timings = {"reproject": time.perf_counter() - t0}
        info = {"conf": dict(self.conf), "timings": timings}
        if self.conf["fill"]:
            from ..densify import fill_holes

            t1 = time.perf_counter()
            depth, support = fill_holes(
                depth,
                mono,
                support,
                reach=int(self.conf["fill_reach"]),
                sigma_color=float(self.conf["fill_sigma"]),
            )
            timings["fill"] = time.perf_counter() - t1
            counts = support_counts(support)
        info["counts"] = counts
        timings["total"] = time.perf_counter() - t0
        return DepthResult(depth, support, info)

    def _plan_for(self, rig: Rig) -> ReprojectPlan:
        """The plan for this rig's cameras and pose: the last one, moved to a new pose when
        only the pose changed (its rays, scratch arrays and threads are kept)."""
        m, r = rig.role("mono"), rig.role("realsense")
        src, dst, T = rig[r], rig[m], rig.transform(r, m)
        plan = self._plan
        if plan is None or not plan.same_cameras(src, dst):
            threads = int(self.conf["threads"])
            plan = ReprojectPlan(src, dst, T, float(self.conf["max_jump"]), threads)
        elif not np.array_equal(plan.T, T):
            plan = plan.moved(T)
        self._plan = plan
        return plan
