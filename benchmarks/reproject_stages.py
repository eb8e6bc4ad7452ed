"""Where rigkit's reprojection spends its time, stage by stage, on one thread (CPU time).

Runs each numba kernel of ``rigkit.fit.reproject_plan.reproject_depth`` on its own, in order, on the
inputs of ``benchmarks/reproject_peers.py`` (``--case``: clean, holes50, holes75, strongest,
real, real2x; or sparse, one measured pixel in 40 x 40) and prints the median CPU time of each
(``time.thread_time``: on a shared machine, time spent waiting for a core does not count), with
how many cells take which path. The fitter itself keeps its scratch arrays between calls and
splits the stages over threads; this script runs them once each, on the whole image, on one
thread.

usage: .venv/bin/python benchmarks/reproject_stages.py [--case holes75] [--size 1080p]
                                                      [--runs 15] [--cache DIR]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np
from reproject_peers import MONO, RS, cached, make_rig, real_case, rendered_case

from rigkit import synthetic as syn
from rigkit.fit import _raster, _raster_project
from rigkit.fit._raster_types import REASON_HOLE, Band, Footprints, Grid, Limits
from rigkit.fit.reproject import ReprojectPlan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--case", default="holes75")
    ap.add_argument("--size", default="1080p", choices=list(MONO))
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--cache", type=Path, help="folder to keep the ray-cast RealSense depth in")
    args = ap.parse_args(argv)
    scene = syn.default_scene()
    R, t = make_rig(MONO["1080p"], 2.0).poses["realsense"]
    cam = RS
    if args.case.startswith("real"):
        cam, depth = real_case(args.case)
    else:
        gt_rs = cached(args.cache, "rs_2", lambda: syn.render(scene, RS, R, t)[1])
        if args.case == "sparse":  # one measured pixel in 40 x 40 (0.06 %)
            depth = np.full_like(gt_rs, np.nan)
            depth[::40, ::40] = gt_rs[::40, ::40]
        elif args.case == "clean":
            depth = syn.degrade_depth(
                gt_rs, seed=1, sigma_at_1m=0, quantum=1e-4, blob_fraction=0.05
            )
        else:
            depth = rendered_case(gt_rs, args.case)
    mono = MONO[args.size]
    T = make_rig(mono, 2.0, cam).transform("realsense", "mono")
    plan = ReprojectPlan(cam, mono, T)  # the fitter's defaults: max_jump 0.05
    rays, P, K, lim = plan.rays, plan.P, plan.K, Limits(*plan.limits)
    h, w, H, W = cam.height, cam.width, mono.height, mono.width
    g = Grid(
        depth, *(np.empty((h, w), np.float32) for _ in range(4)),
        np.zeros((h + 1, w + 1), np.bool_), np.empty(h), np.empty(h),
    )  # fmt: skip
    fp = Footprints(np.empty(h, np.int64), np.empty((h, w, 4), np.int32), np.empty((h, w)))
    no_fp = fp._replace(count=np.zeros(h, np.int64))
    buf, reason = np.empty((H, W), np.float32), np.empty((H, W), np.uint8)
    band = Band(buf, reason, 0, H - 1)
    codes = np.array([1, 3, 0, 4], np.uint8)
    fallback = _raster_project.known_mean(depth[::8, ::8])

    def zero_and_polygon():
        buf[:] = 0
        reason[:] = 0
        pts = np.round(_raster.fov_polygon(g.U, g.V) * 16).astype(np.int32)
        cv2.fillPoly(reason, [pts], int(REASON_HOLE), cv2.LINE_8, 4)

    stages = {
        "stand-in depths (row_fill)": lambda: _raster_project.row_fill(
            depth, fallback, g.fill, 0, h
        ),
        "projection (project_grid)": lambda: _raster_project.project_grid(g, rays, P, 0, h),
        "row spans (row_span)": lambda: _raster_project.row_span(g.V, g.lo, g.hi, 0, h),
        "the three in one pass (place_rows)": lambda: _raster_project.place_rows(
            g, rays, P, fallback, 0, h
        ),
        "full cells (full_cells)": lambda: _raster.full_cells(g, lim.ratio, 0, h),
        "border footprints (boxes)": lambda: _raster.border_footprints(
            g, rays.corners, P, (H, W), lim.ratio, fp, 0, h
        ),
        "the five in one pass (prepare_rows)": lambda: _raster.prepare_rows(
            g, rays, P, fallback, rays.corners, (H, W), lim.ratio, fp, 0, h
        ),
        "zeroing + field of view": zero_and_polygon,
        "cells (rasterise, no footprints)": lambda: _raster.rasterise(g, no_fp, lim, K, band),
        "cells + footprints (rasterise)": lambda: (
            zero_and_polygon(),
            _raster.rasterise(g, fp, lim, K, band),
        ),
        "support codes (finish)": lambda: _raster.finish(band, codes, lim.ratio),
    }
    times = {name: [] for name in stages}
    for _ in range(args.runs + 1):  # the first round compiles or loads the kernels
        for name, fn in stages.items():
            t0 = time.thread_time()
            fn()
            times[name].append(time.thread_time() - t0)
    print(
        f"{args.case} into {args.size}: source {w}x{h}, K = {K}, holes {np.isnan(depth).mean():.1%}"
    )
    for name, ts in times.items():
        print(f"  {name:34s} {statistics.median(ts[1:]) * 1e3:7.2f} ms")
    k = g.IZ > 0
    nk = k[:-1, :-1].astype(int) + k[:-1, 1:] + k[1:, :-1] + k[1:, 1:]
    print(
        f"  cells: {nk.size}, full {g.full[1:h, 1:w].mean():.1%}, with 1-3 measured corners "
        f"{((nk > 0) & (nk < 4)).mean():.1%}, border footprints {int(fp.count.sum())}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
