"""Z-buffered reprojection of a depth map from one camera into another: the plan and the call.

A :class:`ReprojectPlan` holds everything that depends on the cameras and the pose but not on
the depth: the source's undistorted rays, the packed projection, the tolerances, the scratch
arrays and the thread pool. Build it once per (source camera, target camera, pose) and call
:func:`reproject_depth` with each depth map::

    plan = ReprojectPlan(rs_cam, mono_cam, rig.transform("realsense", "mono"), threads=0)
    z, support, counts = reproject_depth(rs_depth, plan)

The numba kernels are in ``_raster*.py``; docs/reproject.md gives the method, the decisions and
the figures.
"""

from __future__ import annotations

import os
import threading
import weakref
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from .. import _check
from ..camera import Camera
from ..errors import InputError
from .base import Support

# Points whose normalised radius exceeds this factor times the mono image's largest (at its
# border) are dropped before distortion: the polynomial can fold them back into the image.
_R_MARGIN = 1.5
# A triangle wider or taller than this many source-pixel footprints in the target is a wrap
# or a point next to the target camera's plane, never a real surface patch.
_MAX_SIDE_FOOTPRINTS = 24
_CODES = np.array([Support.OBSERVED, Support.OCCLUDED, Support.UNKNOWN, Support.OUTSIDE], np.uint8)
_NAMES = ("observed", "occluded", "unknown", "outside")


class ReprojectPlan:
    """What :func:`reproject_depth` needs besides the depth, for one source camera ``src``, one
    target camera ``dst`` and one pose ``T`` (4 x 4, mapping src-frame points into dst's frame,
    metres).

    max_jump: relative depth step between neighbouring source pixels that separates two
    surfaces (0.05 = 5 %). threads: how many threads share the work (0: all this process may
    use, at most 8; the kernels release the GIL and bands of target rows never overlap, so the
    result does not depend on it). reference: draw every cell one at a time in float64 instead
    of a cell row at a time in float32 vector lanes (the reference the tests compare the fast
    path with; 4-5x slower).

    The plan keeps its scratch arrays between calls (about 40 MB at 1280x720: fresh arrays
    cost more than the work, see ``_Scratch``) and its thread pool (starting threads costs each
    call). Concurrent calls with one plan are safe: each takes its own set of scratch arrays.
    """

    def __init__(
        self,
        src: Camera,
        dst: Camera,
        T: np.ndarray,
        max_jump: float = 0.05,
        threads: int = 1,
        reference: bool = False,
        _shared: _Shared | None = None,
    ):
        from . import _raster_cells, _raster_project

        T = np.asarray(T, np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError(f"T must be a finite 4x4 matrix, got shape {T.shape}")
        if isinstance(max_jump, bool) or not isinstance(max_jump, (int, float)) or not max_jump > 0:
            raise InputError(f"max_jump must be a positive number, got {max_jump!r}")
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
            raise InputError(f"threads must be a whole number >= 0, got {threads!r}")
        self.src, self.dst, self.T = src, dst, T
        self.max_jump, self.reference = float(max_jump), bool(reference)
        self.threads = int(threads) or default_threads()
        self._shared = _shared or _Shared(src, dst, self.threads)
        self.P = _raster_project.pack(dst.K, dst.dist, T[:3, :3], T[:3, 3], self._shared.r2max)
        scale = max(dst.fx / src.fx, dst.fy / src.fy, 1e-3)
        self.limits = (
            1.0 + self.max_jump,  # ratio
            float(np.ceil(_MAX_SIDE_FOOTPRINTS * max(scale, 1.0))),  # max_side
            # a jump triangle marks OCCLUDED when it opens to 1.5x a source triangle's area
            1.5 * (dst.fx / src.fx) * (dst.fy / src.fy),  # min_open
            float(np.ceil(scale)) + 2.0,  # reach
        )
        self.K = 0 if self.reference else _raster_cells.cells_per_side(scale)

    def moved(self, T: np.ndarray) -> ReprojectPlan:
        """The same plan for another pose: shares the rays, the scratch arrays and the pool."""
        return ReprojectPlan(
            self.src, self.dst, T, self.max_jump, self.threads, self.reference, self._shared
        )

    def same_cameras(self, src: Camera, dst: Camera) -> bool:
        """Whether this plan was built for these two cameras (intrinsics, distortion, size)."""
        return _key(src) == self._shared.keys[0] and _key(dst) == self._shared.keys[1]

    @property
    def rays(self):
        """The source's undistorted rays (``source_rays``), as a ``_raster_types.Rays``."""
        return self._shared.rays


class _Shared:
    """The parts of a plan that do not depend on the pose: rays, r2max, scratch, pool."""

    def __init__(self, src: Camera, dst: Camera, threads: int):
        from ._raster_types import Rays

        self.keys = (_key(src), _key(dst))
        self.rays = Rays(*source_rays(src))
        self.r2max = max_radius2(dst)
        self.spare: list[dict] = []  # scratch sets between calls, one per concurrent call
        self.pool = None
        if threads > 1:  # the calling thread works too (``_each``): threads - 1 in the pool
            self.pool = ThreadPoolExecutor(threads - 1, thread_name_prefix="rigkit-reproject")
            weakref.finalize(self, self.pool.shutdown, wait=False)


def _key(cam: Camera) -> tuple:
    return (cam.size, cam.K.tobytes(), cam.dist.tobytes())


def source_rays(cam: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised rays of a camera's pixel centres, x/z and y/z as two h x w float32 arrays
    (1 x w and h x 1 when x/z depends on the column only and y/z on the row only, as without
    distortion), and of its pixel corners ((h+1) x (w+1) x 2 float32). Undistorting is the
    costly part, so a plan computes these once."""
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


def reproject_depth(depth: np.ndarray, plan: ReprojectPlan) -> tuple[np.ndarray, np.ndarray, dict]:
    """Z-buffered reprojection of a depth map from ``plan.src`` into ``plan.dst``.

    depth: src.height x src.width float32 metres (z along src's axis), NaN unknown.
    plan: a :class:`ReprojectPlan` for the two cameras and the pose.
    Returns (depth dst.height x dst.width float32 metres, **dst's** z, NaN unknown;
    support uint8 Support codes: OBSERVED, OCCLUDED, UNKNOWN (a RealSense hole) or OUTSIDE;
    counts: Support name -> number of pixels).
    """
    if not isinstance(plan, ReprojectPlan):
        raise InputError(f"plan must be a ReprojectPlan, got {type(plan).__name__}")
    depth = _check.depth(depth, "depth", plan.src.size)
    spare = plan._shared.spare
    work = spare.pop() if spare else {}  # pop/append: safe across threads
    try:
        buf, reason, counts = _run(depth, plan, _Scratch(work))
    finally:
        spare.append(work)
    return buf, reason, {"filled": 0, **{k: int(n) for k, n in zip(_NAMES, counts, strict=True)}}


def _run(depth: np.ndarray, plan: ReprojectPlan, scratch: _Scratch):
    """The stages of one call (threaded); returns (depth, support, counts as int64 array)."""
    from . import _raster, _raster_project
    from ._raster_types import Band, Footprints, Grid, Limits

    src, dst = plan.src, plan.dst
    h, w, H, W = src.height, src.width, dst.height, dst.width
    g = Grid(
        depth,
        *(scratch.get(k, (h, w), np.float32) for k in ("fill", "U", "V", "IZ")),
        scratch.get("full", (h + 1, w + 1), np.bool_, zeros=True),  # the padding stays 0
        scratch.get("lo", h, np.float64),
        scratch.get("hi", h, np.float64),
    )
    fp = Footprints(
        scratch.get("fcount", h, np.int64),
        scratch.get("fbox", (h, w, 4), np.int32),  # only the border pixels' entries are used
        scratch.get("fiz", (h, w), np.float64),
    )
    lim = Limits(*plan.limits)
    rays, P = plan.rays, plan.P
    fallback = _raster_project.known_mean(depth[::8, ::8])
    # Zeroed by the allocator: a large array is fresh pages from the system, which come
    # zeroed, so no pass of ours writes them (np.empty and a fill(0) per band cost 10 ms at
    # 4096x3072 against 5.5 ms for the page faults alone, measured); a smaller one reused from
    # the heap costs calloc's memset, what the fill cost.
    buf = np.zeros((H, W), np.float32)
    reason = np.zeros((H, W), np.uint8)
    pool, workers = plan._shared.pool, plan.threads - 1
    rows = _splits(h, plan.threads)
    bands = _splits(H, 1 if plan.threads == 1 else 4 * plan.threads)  # more bands: balance

    # One task per range of source rows does all the per-row work (``prepare_rows``: rows
    # just outside its range are computed by both neighbours, so no barrier in between).
    _each(
        pool,
        workers,
        lambda a, b: _raster.prepare_rows(
            g, rays, P, fallback, rays.corners, (H, W), lim.ratio, fp, a, b
        ),
        rows,
    )
    # What the RealSense frame covers is HOLE unless depth or OCCLUDED lands on it: one
    # fillPoly over the whole image (each call costs about its polygon's 4,000 edges, so one
    # call per band cost 1.3 ms of CPU at 1080p with 8 bands instead of 0.2 ms, and left two
    # boundary pixels out at 4K). It needs the border rows' placement, so it runs here,
    # between the two pool phases (0.4 ms at 1080p).
    poly = _raster.fov_polygon(g.U, g.V)
    if len(poly) >= 3:
        pts = np.round(poly * 16).astype(np.int32)  # 4 fraction bits
        cv2.fillPoly(reason, [pts], int(_raster.REASON_HOLE), cv2.LINE_8, 4)

    def band(a, b):
        # One task per band of target rows, from rasterising to the support codes, so the
        # band's rows stay in this core's cache.
        rows_ab = Band(buf, reason, a, b - 1)
        _raster.rasterise(g, fp, lim, plan.K, rows_ab)
        return _raster.finish(rows_ab, _CODES, lim.ratio)

    return buf, reason, sum(_each(pool, workers, band, bands))


class _Scratch:
    """Scratch arrays kept in a caller's dict between calls. Fresh arrays for every call cost
    more than the work itself: freeing some 40 MB lets the allocator hand it back to the
    system, and the next call page-faults it in again (18 ms instead of 9 ms per 1080p call
    when the caller drops each result at once, measured)."""

    def __init__(self, store: dict):
        self.store = store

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


def _each(pool: ThreadPoolExecutor | None, workers: int, fn, ranges) -> list:
    """``fn(start, stop)`` for every range, in order of the ranges, returning the results.

    With a pool (of ``workers`` threads), its threads and this one take the next range in turn
    until none is left: the calling thread works instead of waiting (with as many pool threads
    as cores, it competed with them for a core at every phase), and a thread that finishes
    early takes more ranges. A pool thread busy with another call takes none of this call's
    ranges, and this call does not wait for it."""
    if len(ranges) == 1 or pool is None:
        return [fn(*r) for r in ranges]
    out = [None] * len(ranges)
    todo = iter(range(len(ranges)))
    lock = threading.Lock()

    def work():
        while True:
            with lock:
                k = next(todo, None)
            if k is None:
                return
            try:
                out[k] = fn(*ranges[k])
            except BaseException:
                with lock:  # an error: hand out no more ranges
                    for _ in todo:
                        pass
                raise

    futures = [pool.submit(work) for _ in range(min(workers, len(ranges) - 1))]
    try:
        work()
    finally:
        # no range is left to hand out: a task not yet started (its pool thread busy with
        # another call) is cancelled; those started may still use this call's arrays
        started = [f for f in futures if not f.cancel()]
        for f in started:
            f.exception()
    for f in started:
        f.result()  # a pool thread's error
    return out


def default_threads() -> int:
    """Threads for the kernels: the CPUs this process may use, at most 8."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(8, n))
