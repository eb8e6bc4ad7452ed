"""The rasteriser of two versions of rigkit's reprojection against each other, in one process.

``benchmarks/reproject_versions.py`` times the whole call; this times only the z-buffer stage
(``_raster.rasterise``: cell rows, scalar cells and, with ``--footprints``, the border
footprints), on one thread, on the same grid, call by call in turns, and checks that both
versions write the same depth (1/z) and reason codes. It does this twice, allocating the
baseline's arrays first and then this checkout's first, and prints both ratios and their
geometric mean. Each call zeroes its two buffers first
(about 0.4 ms of CPU at 1080p, in both versions). The grid (stand-ins, projection, full
cells) is built by each version's own kernels. The stage is about half of a call on
hole-heavy depth (``benchmarks/reproject_stages.py``), so a change in it shows here at twice
the contrast, and with less noise from the other stages.

``--baseline``: a folder holding a ``rigkit`` package (``git archive COMMIT rigkit | tar -x -C
DIR``). numba's cache keys a kernel by its own file only: after editing ``_raster_cells.py``
alone, delete ``rigkit/fit/__pycache__/*.nbi`` and ``*.nbc`` before timing, or ``_raster``'s
kernels still hold the old cell passes.

usage: .venv/bin/python benchmarks/reproject_rasterise.py --baseline DIR [--size 1080p]
                                        [--cases clean holes75] [--runs 15] [--footprints]
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import time
from pathlib import Path

import numpy as np
from reproject_peers import MONO, RS, cached, make_rig, real_case, rendered_case
from reproject_versions import load_baseline

from rigkit import synthetic as syn


def stage(package: str, cam, depth, mono, footprints: bool):
    """A no-argument function that zeroes the buffers and rasterises with ``package``'s
    kernels, and the two buffers it writes."""
    raster = importlib.import_module(f"{package}.fit._raster")
    project = importlib.import_module(f"{package}.fit._raster_project")
    types = importlib.import_module(f"{package}.fit._raster_types")
    plan_mod = importlib.import_module(f"{package}.fit.reproject_plan")
    T = make_rig(mono, 2.0, cam).transform("realsense", "mono")
    plan = plan_mod.ReprojectPlan(cam, mono, T)
    lim = types.Limits(*plan.limits)
    h, w, H, W = cam.height, cam.width, mono.height, mono.width
    g = types.Grid(
        depth, *(np.empty((h, w), np.float32) for _ in range(4)),
        np.zeros((h + 1, w + 1), np.bool_), np.empty(h), np.empty(h),
    )  # fmt: skip
    fp = types.Footprints(np.zeros(h, np.int64), np.empty((h, w, 4), np.int32), np.empty((h, w)))
    project.place_rows(g, plan.rays, plan.P, project.known_mean(depth[::8, ::8]), 0, h)
    raster.full_cells(g, lim.ratio, 0, h)
    if footprints:
        raster.border_footprints(g, plan.rays.corners, plan.P, (H, W), lim.ratio, fp, 0, h)
    buf, reason = np.zeros((H, W), np.float32), np.zeros((H, W), np.uint8)
    band = types.Band(buf, reason, 0, H - 1)

    def run():
        buf.fill(0)
        reason.fill(0)
        raster.rasterise(g, fp, lim, plan.K, band)

    return run, buf, reason


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--baseline", type=Path, required=True)
    ap.add_argument("--cases", nargs="+", default=["clean", "holes50", "holes75"])
    ap.add_argument("--size", default="1080p", choices=list(MONO))
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--footprints", action="store_true", help="paint the border footprints too")
    ap.add_argument("--cache", type=Path, help="folder to keep the ray-cast RealSense depth in")
    args = ap.parse_args(argv)
    load_baseline(args.baseline)
    R, t = make_rig(MONO["1080p"], 2.0).poses["realsense"]
    gt_rs = cached(args.cache, "rs_2", lambda: syn.render(syn.default_scene(), RS, R, t)[1])
    mono = MONO[args.size]
    for case in args.cases:
        cam = RS
        if case == "clean":
            depth = syn.degrade_depth(
                gt_rs, seed=1, sigma_at_1m=0, quantum=1e-4, blob_fraction=0.05
            )
        elif case.startswith("real"):
            cam, depth = real_case(case)
        else:
            depth = rendered_case(gt_rs, case)
        # Which version's arrays are allocated first moved the ratio by 5-7 % (placement in
        # memory and cache): both orders, and their geometric mean.
        ratios, same = [], True
        for versions in (("rigkit_baseline", "rigkit"), ("rigkit", "rigkit_baseline")):
            fns = {p: stage(p, cam, depth, mono, args.footprints) for p in versions}
            cpu = {p: [] for p in fns}
            order, rng = list(fns), np.random.default_rng(0)
            for k in range(args.runs + 1):  # the first round loads or compiles the kernels
                rng.shuffle(order)
                for p in order:
                    t0 = time.thread_time()
                    fns[p][0]()
                    if k:
                        cpu[p].append(time.thread_time() - t0)
            (_, b0, r0), (_, b1, r1) = fns["rigkit_baseline"], fns["rigkit"]
            same = same and np.array_equal(b0, b1) and np.array_equal(r0, r1)
            old, new = (statistics.median(cpu[p]) * 1e3 for p in ("rigkit_baseline", "rigkit"))
            ratios.append((old, new))
        (o1, n1), (o2, n2) = ratios
        print(
            f"{case:9s} {args.size:5s} baseline {o1:6.2f} / {o2:6.2f} ms CPU | this checkout "
            f"{n1:6.2f} / {n2:6.2f} ms | ratio {n1 / o1:4.2f} / {n2 / o2:4.2f}, mean "
            f"{np.sqrt(n1 / o1 * n2 / o2):4.2f}x | same 1/z and reasons: {same}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
