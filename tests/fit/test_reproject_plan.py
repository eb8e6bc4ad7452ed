"""The plan's threading (``reproject_plan._each``) and the fused per-row pass it runs
(``_raster.prepare_rows``, issue 12, round 5)."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from rigkit.camera import Camera
from rigkit.fit import _raster, _raster_project
from rigkit.fit import reproject_plan as rp
from rigkit.fit._raster_types import Footprints, Grid, Limits
from rigkit.fit.reproject import ReprojectPlan, reproject_depth


def _cam(w, h, f, dist=()):
    return Camera(w, h, [[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], list(dist))


def _setup(seed=0):
    """A distorted source (rays not separable) with 15 % holes and an empty row, into a
    distorted target."""
    rng = np.random.default_rng(seed)
    src = _cam(40, 30, 35.0, [0.05, -0.02, 0.001, 0.0005])
    dst = _cam(90, 70, 70.0, [-0.03, 0.01, 0.0, 0.0])
    T = np.eye(4)
    T[:3, 3] = [-0.05, 0.01, 0.0]
    i, j = np.mgrid[0:30, 0:40]
    depth = (2.0 + 0.004 * j + 0.002 * i + rng.uniform(0, 0.01, (30, 40))).astype(np.float32)
    depth[5:12, 20:] += 0.5  # a farther patch: depth edges
    depth[rng.random((30, 40)) < 0.15] = np.nan
    depth[11] = np.nan  # an empty row (its stand-ins are the fallback)
    return src, dst, T, depth


def _buffers(depth, garbage):
    h, w = depth.shape
    g = Grid(
        depth,
        *(np.full((h, w), garbage, np.float32) for _ in range(4)),
        np.zeros((h + 1, w + 1), np.bool_),
        np.full(h, garbage),
        np.full(h, garbage),
    )
    g.full[1:h, 1:w] = True  # every cell must be written; the padding stays False
    fp = Footprints(np.full(h, -1, np.int64), np.zeros((h, w, 4), np.int32), np.zeros((h, w)))
    return g, fp


@pytest.mark.parametrize("order", ["forward", "backward"])
def test_prepare_rows_on_row_ranges_equals_the_three_passes_over_the_whole_image(order):
    src, dst, T, depth = _setup()
    plan = ReprojectPlan(src, dst, T)
    lim, rays, P = Limits(*plan.limits), plan.rays, plan.P
    h = depth.shape[0]
    fallback = _raster_project.known_mean(depth[::8, ::8])
    shape = (dst.height, dst.width)
    ref, fref = _buffers(depth, 0.0)
    _raster_project.place_rows(ref, rays, P, fallback, 0, h)
    _raster.full_cells(ref, lim.ratio, 0, h)
    _raster.border_footprints(ref, rays.corners, P, shape, lim.ratio, fref, 0, h)
    assert fref.count.sum() > 100 and ref.full.sum() > 300  # both border pixels and full cells

    g, fp = _buffers(depth, 7.0)
    ranges = [(0, 1), (1, 2), (2, 11), (11, 12), (12, 29), (29, 30)]  # 1-row ranges, both ends
    for a, b in ranges if order == "forward" else ranges[::-1]:
        _raster.prepare_rows(g, rays, P, fallback, rays.corners, shape, lim.ratio, fp, a, b)
    for name in ("fill", "U", "V", "IZ", "full", "lo", "hi"):
        np.testing.assert_array_equal(getattr(g, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(fp.count, fref.count)
    for i in range(h):
        n = fref.count[i]
        np.testing.assert_array_equal(fp.boxes[i, :n], fref.boxes[i, :n])
        np.testing.assert_array_equal(fp.izs[i, :n], fref.izs[i, :n])


def test_each_runs_every_range_once_in_order_and_needs_no_free_pool_thread():
    pool = ThreadPoolExecutor(1)
    release = threading.Event()
    blocker = pool.submit(release.wait)  # the only pool thread is busy (another call's work)
    seen = []
    ranges = [(k, k + 1) for k in range(6)]
    try:
        out = rp._each(pool, 1, lambda a, b: seen.append(a) or a * 10, ranges)
    finally:
        release.set()
        blocker.result()
    assert out == [0, 10, 20, 30, 40, 50]
    assert sorted(seen) == list(range(6))  # the calling thread did them all, once each

    threads = set()

    def slow(a, b):
        threads.add(threading.get_ident())
        time.sleep(0.01)
        return a

    assert rp._each(pool, 1, slow, ranges) == list(range(6))
    assert threading.get_ident() in threads  # the caller works beside the pool
    pool.shutdown()


def test_each_passes_an_error_on_and_leaves_no_range_running():
    pool = ThreadPoolExecutor(2)
    started, lock = [], threading.Lock()

    def fn(a, b):
        with lock:
            started.append(a)
        time.sleep(0.005)
        if a == 1:
            raise ValueError("range 1")
        return a

    with pytest.raises(ValueError, match="range 1"):
        rp._each(pool, 2, fn, [(k, k + 1) for k in range(40)])
    n = len(started)
    time.sleep(0.05)
    assert len(started) == n < 40  # nothing started after _each returned
    pool.shutdown()


def test_concurrent_calls_with_one_threaded_plan_give_the_single_call_result():
    src, dst, T, depth = _setup(1)
    plan = ReprojectPlan(src, dst, T, threads=2)
    d1, s1, c1 = reproject_depth(depth, ReprojectPlan(src, dst, T, threads=1))
    results = [None] * 4

    def call(k):
        results[k] = [reproject_depth(depth, plan) for _ in range(5)]

    workers = [threading.Thread(target=call, args=(k,)) for k in range(4)]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    for runs in results:
        for d, s, c in runs:
            np.testing.assert_array_equal(d, d1)
            np.testing.assert_array_equal(s, s1)
            assert c == c1
