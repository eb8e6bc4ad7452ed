"""How rigkit's reprojection uses its threads: wall time, CPU time and the critical path.

Times ``reproject_depth`` on one thread and on ``--threads`` with rs.align, call by call in a
shuffled order, on the inputs of ``benchmarks/reproject_peers.py``, and records every task the
plan's ``_each`` runs (which thread, its CPU time by ``time.thread_time``). Besides the wall
time it prints the **critical path**: the calling thread's CPU time outside the tasks plus, for
each phase, the most CPU time any one thread spent in it (or the phase's CPU time over the
cores, if more). On a shared machine the other processes take cores away, and the wall time on
several threads says more about them than about rigkit; the critical path is what the wall time
would be on idle cores, less memory contention (issue 12, round 5). Use it for direction and
compare versions on it; the speed criterion is the wall time of ``reproject_peers.py`` on a
quiet machine.

Works with any rigkit on ``PYTHONPATH`` whose ``reproject_plan._each`` is either
``(pool, fn, ranges, meanwhile=None)`` (before round 5) or ``(pool, workers, fn, ranges)``.

usage: .venv/bin/python benchmarks/reproject_threads.py [--cases holes75 clean] [--sizes 1080p]
                                                       [--threads 2] [--runs 21] [--cache DIR]
"""

from __future__ import annotations

import argparse
import inspect
import os
import statistics
import threading
import time
from pathlib import Path

import numpy as np
from reproject_peers import MONO, RS, RsAlign, cached, make_rig, real_case, rendered_case

from rigkit import synthetic as syn
from rigkit.fit import reproject_plan as rp
from rigkit.fit.reproject import ReprojectPlan, reproject_depth

_ORIGINAL = rp._each
_NEW = "workers" in inspect.signature(_ORIGINAL).parameters
_LOG: list = []  # per phase of the current call: [(thread id, CPU s) per task, meanwhile CPU]


def _recording_each(pool, *args, meanwhile=None):
    """``_each`` of either signature, logging each task's thread and CPU time."""
    if _NEW:
        workers, fn, ranges = args
    else:
        fn, ranges = args[:2]
        meanwhile = args[2] if len(args) > 2 else meanwhile
    tasks, extra = [], []

    def task(a, b):
        c0 = time.thread_time()
        out = fn(a, b)
        tasks.append((threading.get_ident(), time.thread_time() - c0))
        return out

    def aside():
        c0 = time.thread_time()
        meanwhile()
        extra.append(time.thread_time() - c0)

    if _NEW:
        out = _ORIGINAL(pool, workers, task, ranges)
    else:
        out = _ORIGINAL(pool, task, ranges, aside if meanwhile else None)
    _LOG.append((tasks, sum(extra)))
    return out


def critical_path(main_cpu: float, main_id: int, phases: list, cores: int) -> float:
    """The calling thread's CPU outside the tasks, plus each phase's longest thread."""
    total = main_cpu
    for tasks, aside in phases:
        per = {}
        for tid, c in tasks:
            per[tid] = per.get(tid, 0.0) + c
        total -= per.get(main_id, 0.0) + aside
        per[main_id] = per.get(main_id, 0.0) + aside
        total += max(max(per.values()), sum(per.values()) / cores)
    return total


def source(case: str, gt_rs: np.ndarray):
    if case == "clean":
        return RS, syn.degrade_depth(gt_rs, seed=1, sigma_at_1m=0, quantum=1e-4, blob_fraction=0.05)
    if case.startswith("real"):
        return real_case(case)
    return RS, rendered_case(gt_rs, case)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=["holes75", "clean"])
    ap.add_argument("--sizes", nargs="+", default=["1080p"], choices=list(MONO))
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--cache", type=Path, help="folder to keep the ray-cast RealSense depth in")
    args = ap.parse_args(argv)
    rp._each = _recording_each
    cores = min(args.threads, len(os.sched_getaffinity(0)))
    scene = syn.default_scene()
    R, t = make_rig(MONO["1080p"], 2.0).poses["realsense"]
    gt_rs = cached(args.cache, "rs_2", lambda: syn.render(scene, RS, R, t)[1])
    print(f"rigkit {rp.__file__}; {args.threads} threads on {cores} cores; load {os.getloadavg()}")
    for case in args.cases:
        cam, src = source(case, gt_rs)
        for size in args.sizes:
            mono = MONO[size]
            T = make_rig(mono, 2.0, cam).transform("realsense", "mono")
            align = RsAlign(mono, T, src=cam)
            frames = align.frameset(src)
            plans = {n: ReprojectPlan(cam, mono, T, threads=n) for n in (1, args.threads)}
            names = ["rs.align", "1 thread", f"{args.threads} threads"]
            fns = {names[0]: lambda align=align, frames=frames: align.run(frames)}
            for name, plan in zip(names[1:], plans.values(), strict=True):
                fns[name] = lambda plan=plan, src=src: reproject_depth(src, plan)
            for fn in fns.values():  # warm: compile or load, scratch arrays, pool threads
                fn()
                fn()
            wall = {k: [] for k in fns}
            cpu = {k: [] for k in fns}
            crit = []
            order, rng = list(fns), np.random.default_rng(0)
            for _ in range(args.runs):
                rng.shuffle(order)
                for name in order:
                    _LOG.clear()
                    p0, c0, w0 = time.process_time(), time.thread_time(), time.perf_counter()
                    fns[name]()
                    wall[name].append(time.perf_counter() - w0)
                    cpu[name].append(time.process_time() - p0)
                    if name == names[2]:
                        main_cpu = time.thread_time() - c0
                        crit.append(critical_path(main_cpu, threading.get_ident(), _LOG, cores))
            med = {k: statistics.median(v) for k, v in wall.items()}
            mc = {k: statistics.median(v) for k, v in cpu.items()}
            cp = statistics.median(crit)
            a = med["rs.align"]
            print(
                f"{case:9s} {size:5s} rs.align {a * 1e3:6.2f} ms (CPU {mc['rs.align'] * 1e3:6.2f})"
                f" | 1 thread {med[names[1]] * 1e3:6.2f} ({med[names[1]] / a:4.2f}x,"
                f" CPU {mc[names[1]] * 1e3:6.2f})"
                f" | {names[2]} {med[names[2]] * 1e3:6.2f} ({med[names[2]] / a:4.2f}x,"
                f" CPU {mc[names[2]] * 1e3:6.2f}, critical path {cp * 1e3:6.2f} ="
                f" {cp / mc['rs.align']:4.2f}x rs.align's CPU,"
                f" {mc[names[1]] / cp:4.2f}x faster than 1 thread's CPU)",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
