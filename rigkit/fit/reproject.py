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

The numba kernels live in ``_raster_project.py`` (projection) and ``_raster.py`` (z-buffer);
docs/reproject.md gives the decisions and figures.
"""

from __future__ import annotations

import os
import time
import weakref
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from .. import _check
from ..camera import Camera
from ..errors import InputError, RigkitError
from ..rig import Rig
from . import register
from .base import DepthResult, FitterBase, Support

# Points whose normalised radius exceeds this factor times the mono image's largest (at its
# border) are dropped before distortion: the polynomial can fold them back into the image.
_R_MARGIN = 1.5
# A triangle wider or taller than this many source-pixel footprints in the target is a wrap
# or a point next to the mono camera's plane, never a real surface patch.
_MAX_SIDE_FOOTPRINTS = 24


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

    default_conf = {
        "max_jump": 0.05,
        "threads": 0,
        "fill": False,
        "fill_reach": 24,
        "fill_sigma": 16.0,
    }
    needs_rig = True
    needs_color = False

    def __init__(self, **options):
        super().__init__(**options)
        jump = self.conf["max_jump"]
        if not isinstance(jump, (int, float)) or not jump > 0:
            raise InputError(f"max_jump must be a positive number, got {jump!r}")
        self._rays_cache: dict = {}  # per RealSense camera: its centre and corner rays
        self._r2_cache: dict = {}  # per mono camera: max_radius2
        self._pool: ThreadPoolExecutor | None = None  # kept: starting threads costs each call
        self._spare: list[dict] = []  # scratch arrays between calls (one set per concurrent call)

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
        work = self._spare.pop() if self._spare else {}  # pop/append: safe across threads
        try:
            depth, support, counts = reproject_depth(
                rs_depth,
                rs_cam,
                mono_cam,
                rig.transform(r, m),
                max_jump=float(self.conf["max_jump"]),
                rays=self._rays(rs_cam),
                threads=self._n_threads(),
                pool=self._threads(),
                r2max=self._r2max(mono_cam),
                work=work,
            )
        finally:
            self._spare.append(work)
        info = {"conf": dict(self.conf), "seconds_reproject": time.perf_counter() - t0}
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
            info["seconds_fill"] = time.perf_counter() - t1
            counts = {s.name.lower(): int(np.count_nonzero(support == s)) for s in Support}
        info["counts"] = counts
        info["seconds"] = time.perf_counter() - t0
        return DepthResult(depth, support, info)

    def _n_threads(self) -> int:
        return int(self.conf["threads"]) or default_threads()

    def _threads(self) -> ThreadPoolExecutor | None:
        n = self._n_threads()
        if n <= 1:
            return None
        if self._pool is None:
            self._pool = ThreadPoolExecutor(n, thread_name_prefix="rigkit-reproject")
            weakref.finalize(self, self._pool.shutdown, wait=False)
        return self._pool

    def _r2max(self, cam: Camera) -> float:
        key = (cam.size, cam.K.tobytes(), cam.dist.tobytes())
        if key not in self._r2_cache:
            self._r2_cache.clear()
            self._r2_cache[key] = max_radius2(cam)
        return self._r2_cache[key]

    def _rays(self, cam: Camera):
        key = (cam.size, cam.K.tobytes(), cam.dist.tobytes())
        if key not in self._rays_cache:
            self._rays_cache.clear()  # one RealSense per fitter in practice: keep one entry
            self._rays_cache[key] = source_rays(cam)
        return self._rays_cache[key]


def source_rays(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised rays of a camera's pixel centres, x/z and y/z as two h x w float32 arrays
    (1 x w and h x 1 when x/z depends on the column only and y/z on the row only, as without
    distortion), and of its pixel corners ((h+1) x (w+1) x 2 float32). Undistorting is the
    costly part, so fitters cache these."""
    centres = cam.pixel_rays().astype(np.float32)
    u, v = np.meshgrid(np.arange(cam.width + 1) - 0.5, np.arange(cam.height + 1) - 0.5)
    corners = cam.undistort_points(np.stack([u.ravel(), v.ravel()], axis=1))
    rx, ry = centres[..., 0], centres[..., 1]
    if np.all(rx == rx[:1]) and np.all(ry == ry[:, :1]):  # exactly separable: read less
        rx, ry = rx[:1], ry[:, :1]
    return (
        np.ascontiguousarray(rx),
        np.ascontiguousarray(ry),
        corners.reshape(cam.height + 1, cam.width + 1, 2).astype(np.float32),
    )


def max_radius2(cam: Camera) -> float:
    """Largest normalised radius² worth distorting for ``cam``: ``_R_MARGIN``² times that of its
    image border (inf without distortion)."""
    if not cam.has_distortion:
        return float("inf")
    n = 64
    xs, ys = np.linspace(-0.5, cam.width - 0.5, n), np.linspace(-0.5, cam.height - 0.5, n)
    border = np.concatenate(
        [
            np.stack([xs, np.full(n, -0.5)], 1),
            np.stack([xs, np.full(n, cam.height - 0.5)], 1),
            np.stack([np.full(n, -0.5), ys], 1),
            np.stack([np.full(n, cam.width - 0.5), ys], 1),
        ]
    )
    r2 = np.sum(cam.undistort_points(border) ** 2, axis=1)
    return float(_R_MARGIN**2 * np.max(r2))


def reproject_depth(
    depth: np.ndarray,
    src: Camera,
    dst: Camera,
    T: np.ndarray,
    max_jump: float = 0.05,
    rays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    threads: int = 1,
    pool: ThreadPoolExecutor | None = None,
    r2max: float | None = None,
    work: dict | None = None,
    scalar_only: bool = False,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Z-buffered reprojection of a depth map from camera ``src`` into camera ``dst``.

    depth: src.height x src.width float32 metres (z along src's axis), NaN unknown. T: 4 x 4
    mapping src-frame points into dst's frame (metres). max_jump: relative depth step that
    separates two surfaces. rays: ``source_rays(src)`` if already computed. threads: how many
    threads share the work (the kernels release the GIL; bands of target rows never overlap);
    pool: an executor with that many workers to run them in (else one is made for the call);
    r2max: ``max_radius2(dst)`` if already computed; work: a dict this function may keep its
    scratch arrays in between calls (about 40 MB at 1280x720; not shared by concurrent calls);
    scalar_only: draw every cell one at a time in float64 instead of a cell row at a time in
    float32 vector lanes (the reference the tests compare the fast path with; 4-5x slower).
    Returns (depth dst.height x dst.width float32 metres, **dst's** z, NaN unknown;
    support uint8 Support codes: OBSERVED, OCCLUDED, UNKNOWN (a RealSense hole) or OUTSIDE;
    counts: Support name -> number of pixels).
    """
    from . import _raster

    depth = _check.depth(depth, "depth", src.size)
    T = np.asarray(T, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"T must be a finite 4x4 matrix, got shape {T.shape}")
    rx, ry, corners = rays if rays is not None else source_rays(src)
    r2max = max_radius2(dst) if r2max is None else r2max
    P = _raster.pack(dst.K, dst.dist, T[:3, :3], T[:3, 3], r2max)
    h, W, H = src.height, dst.width, dst.height
    fallback = _raster.known_mean(depth[::8, ::8])
    scratch = _Scratch(work)
    w = src.width
    fill, U, V, IZ = (scratch.get(k, (h, w), np.float32) for k in ("fill", "U", "V", "IZ"))
    lo, hi = scratch.get("lo", h, np.float64), scratch.get("hi", h, np.float64)
    full = scratch.get("full", (h + 1, w + 1), np.bool_, zeros=True)  # the padding stays 0
    fcount = scratch.get("fcount", h, np.int64)
    fbox = scratch.get("fbox", (h, w, 4), np.int32)  # only the border pixels' entries are used
    fiz = scratch.get("fiz", (h, w), np.float64)
    buf = np.empty((H, W), np.float32)  # each band zeroes its own rows (in its thread)
    reason = np.empty((H, W), np.uint8)
    scale = max(dst.fx / src.fx, dst.fy / src.fy, 1e-3)
    max_side = float(np.ceil(_MAX_SIDE_FOOTPRINTS * max(scale, 1.0)))
    reach = float(np.ceil(scale)) + 2.0
    # a jump triangle marks OCCLUDED when it opens to 1.5x a source triangle's target area
    min_open = 1.5 * (dst.fx / src.fx) * (dst.fy / src.fy)
    K = 0 if scalar_only else _raster.cells_per_side(scale)
    ratio = 1.0 + max_jump
    codes = np.array(
        [Support.OBSERVED, Support.OCCLUDED, Support.UNKNOWN, Support.OUTSIDE], np.uint8
    )
    threads = max(1, int(threads))
    rows = _splits(h, threads)
    bands = _splits(H, 1 if threads == 1 else 4 * threads)  # more bands than threads: balance

    def per_rows(a, b):
        _raster.row_fill(depth, fallback, fill, a, b)
        _raster.project_grid(depth, rx, ry, fill, P, U, V, IZ, a, b)
        _raster.row_span(V, lo, hi, a, b)

    own = pool is None and threads > 1
    if own:
        pool = ThreadPoolExecutor(threads)
    try:
        _each(pool, per_rows, rows)
        _each(pool, lambda a, b: _raster.full_cells(depth, IZ, ratio, full, a, b), rows)

        def flags(a, b):
            _raster.border_footprints(
                depth, corners, P, U, V, IZ, full, ratio, H, W, fcount, fbox, fiz, a, b
            )

        _each(pool, flags, rows)
        # what the RealSense frame covers is HOLE unless depth or OCCLUDED lands on it
        poly = _raster.fov_polygon(U, V)
        pts = np.round(poly * 16).astype(np.int32) if len(poly) >= 3 else None  # 4 fraction bits
        args = (
            depth, fill, U, V, IZ, full, fcount, fbox, fiz, lo, hi, ratio, max_side, min_open,
            reach, K,
        )  # fmt: skip

        def band(a, b):
            # One task per band of target rows, from zeroing to the support codes, so the
            # band's rows stay in this core's cache; the polygon is moved by whole pixels
            # (exact in fixed point), which fills the band's rows as it fills the full image.
            buf[a:b] = 0
            reason[a:b] = 0
            if pts is not None:
                shifted = pts - np.array([0, a * 16], np.int32)
                cv2.fillPoly(reason[a:b], [shifted], int(_raster.REASON_HOLE), cv2.LINE_8, 4)
            _raster.rasterise(*args, buf, reason, a, b - 1)
            return _raster.finish(buf, reason, codes, ratio, a, b)

        counts = sum(_each(pool, band, bands))
    finally:
        if own:
            pool.shutdown()
    names = ("observed", "occluded", "unknown", "outside")
    return buf, reason, {"filled": 0, **{k: int(n) for k, n in zip(names, counts, strict=True)}}


class _Scratch:
    """Scratch arrays kept in a caller's dict between calls. Fresh arrays for every call cost
    more than the work itself: freeing some 40 MB lets the allocator hand it back to the
    system, and the next call page-faults it in again (18 ms instead of 9 ms per 1080p call
    when the caller drops each result at once, measured)."""

    def __init__(self, store: dict | None):
        self.store = {} if store is None else store

    def get(self, name, shape, dtype, zeros=False) -> np.ndarray:
        shape = shape if isinstance(shape, tuple) else (shape,)
        a = self.store.get(name)
        if a is None or a.shape != shape or a.dtype != dtype:
            a = (np.zeros if zeros else np.empty)(shape, dtype)
            self.store[name] = a
        return a


def _splits(n: int, parts: int) -> list[tuple[int, int]]:
    """[start, stop) ranges cutting range(n) into at most ``parts`` near-equal pieces."""
    parts = max(1, min(parts, n))
    edges = [n * k // parts for k in range(parts + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def _each(pool: ThreadPoolExecutor | None, fn, ranges):
    """Run ``fn(start, stop)`` for every range (in the pool when there are several)."""
    if len(ranges) == 1 or pool is None:
        return [fn(*r) for r in ranges]
    return list(pool.map(lambda r: fn(*r), ranges))


def default_threads() -> int:
    """Threads for the kernels: the CPUs this process may use, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(8, n))
