"""Two versions of rigkit's reprojection against each other and rs.align, in one process.

Loads a second copy of rigkit from ``--baseline`` (a folder holding a ``rigkit`` package, e.g.
``git archive COMMIT rigkit | tar -x -C DIR``) under another name, next to this checkout's, and
times both on one thread (``--threads`` for more) with rs.align, call by call in a shuffled
order, on the inputs of ``benchmarks/reproject_peers.py`` (``--cases``). Prints wall-clock and
CPU medians (``time.thread_time``, which a busy shared machine inflates less; with
``--threads`` > 1 the process's, ``time.process_time``, since the work runs in the pool's
threads) and their ratios to rs.align, and checks that both versions give the same depth and
support codes.

On two threads the slots are not even: with the same code in both, "this checkout" took 12-30 %
more time than "baseline" in either build order (issue 12, round 4). Compare a change both ways
there: once as here, once with ``--baseline`` an export of this checkout and ``PYTHONPATH`` an
export of the baseline, and take the geometric mean of the two ratios.

usage: .venv/bin/python benchmarks/reproject_versions.py --baseline DIR [--cases clean holes75]
                                                        [--sizes 1080p 4k] [--runs 15]
                                                        [--threads 1] [--order both]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from reproject_peers import MONO, RS, RsAlign, cached, make_rig, real_case, rendered_case

from rigkit import synthetic as syn


def load_baseline(folder: Path, name: str = "rigkit_baseline"):
    """The ``FITTERS`` of the rigkit package in ``folder``, imported as ``name``."""
    init = folder / "rigkit" / "__init__.py"
    spec = importlib.util.spec_from_file_location(
        name, init, submodule_search_locations=[str(init.parent)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    importlib.import_module(f"{name}.fit.reproject")
    return importlib.import_module(f"{name}.fit").FITTERS


def rounds(fns: dict, runs: int, clock=time.thread_time) -> dict:
    """name -> (median wall s, median CPU s, last output), taking turns in a shuffled order.
    CPU time by ``clock``: this thread's, or with threads the whole process's."""
    outs = {name: fn() for name, fn in fns.items()}  # warm
    wall, cpu = {k: [] for k in fns}, {k: [] for k in fns}
    order, rng = list(fns), np.random.default_rng(0)
    for _ in range(runs):
        rng.shuffle(order)
        for name in order:
            c0, w0 = clock(), time.perf_counter()
            outs[name] = fns[name]()
            cpu[name].append(clock() - c0)
            wall[name].append(time.perf_counter() - w0)
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k]), outs[k]) for k in fns}


def time_case(case, size, cam, src, baseline, checkout, args, checkout_first=False) -> str:
    """One line: both versions and rs.align on ``src`` (in camera ``cam``) into ``size``.
    ``checkout_first``: this checkout's fitter is built and warmed (its scratch arrays and
    thread pool made) before the baseline's (the order moved a ratio by up to 7 % on one
    thread, issue 12, round 3)."""
    mono = MONO[size]
    rig = make_rig(mono, 2.0, cam)
    image = np.zeros((mono.height, mono.width, 3), np.uint8)
    align = RsAlign(mono, rig.transform("realsense", "mono"), src=cam)
    frames = align.frameset(src)
    makers = [("baseline", baseline["reproject"]), ("this checkout", checkout["reproject"])]
    fns = {"rs.align": lambda: align.run(frames)}
    for name, maker in makers[::-1] if checkout_first else makers:
        fitter = maker(threads=args.threads)
        fns[name] = lambda fitter=fitter: fitter.fit(image, None, src, rig)
    res = rounds(
        fns,
        args.runs,
        # on more threads the work runs in the pool's threads: count the process's CPU time
        time.thread_time if args.threads == 1 else time.process_time,
    )
    a_wall, a_cpu, _ = res["rs.align"]
    a, b = res["baseline"][2], res["this checkout"][2]
    same = np.array_equal(a.depth, b.depth, equal_nan=True)
    same_support = np.array_equal(a.support, b.support)
    first = "checkout first" if checkout_first else "baseline first"
    line = f"{case:9s} {size:5s} {first} rs.align {a_wall * 1e3:6.1f} ms (CPU {a_cpu * 1e3:6.1f})"
    for name in ("baseline", "this checkout"):
        w, c, _ = res[name]
        line += f" | {name} {w * 1e3:6.1f} ({w / a_wall:4.2f}x) CPU {c / a_cpu:4.2f}x"
    return line + f" | same depth: {same}, same support: {same_support}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--baseline", type=Path, required=True)
    ap.add_argument("--cases", nargs="+", default=["clean", "holes75", "real"])
    ap.add_argument("--sizes", nargs="+", default=["1080p", "4k"], choices=list(MONO))
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--order",
        choices=["both", "baseline"],
        default="both",
        help="which version is built first: both orders in turn, or the baseline only",
    )
    ap.add_argument("--cache", type=Path, help="folder to keep the ray-cast RealSense depth in")
    args = ap.parse_args(argv)
    baseline = load_baseline(args.baseline)
    from rigkit.fit import FITTERS as checkout

    scene = syn.default_scene()
    R, t = make_rig(MONO["1080p"], 2.0).poses["realsense"]
    gt_rs = cached(args.cache, "rs_2", lambda: syn.render(scene, RS, R, t)[1])
    for case in args.cases:
        cam = RS
        if case == "clean":
            src = syn.degrade_depth(gt_rs, seed=1, sigma_at_1m=0, quantum=1e-4, blob_fraction=0.05)
        elif case.startswith("real"):
            cam, src = real_case(case)
        else:
            src = rendered_case(gt_rs, case)
        for size in args.sizes:
            for checkout_first in {"both": (False, True), "baseline": (False,)}[args.order]:
                line = time_case(case, size, cam, src, baseline, checkout, args, checkout_first)
                print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
