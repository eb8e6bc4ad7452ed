"""Scaling of ``rigkit fit --scheduler`` (issue 16, docs/scale.md), in four parts:

- ``overhead``: what a Dask task costs on this machine (``local:2``): no-op tasks, one at a
  time (round trip) and many at once (throughput), then small real frames (reproject,
  160x120, in memory) in chunks of 1..64 frames against the same frames fitted inline; the
  break-even chunk size is where the per-task cost falls under 5 % of the chunk's work.
- ``scaling``: ``--frames`` frames of 640x480 RealSense + 1920x1080 mono with ``feature``
  through the CLI: the plain local batch (1 process, and 2 processes on half the frames each),
  ``--scheduler local:1`` and ``--scheduler local:2``. Prints frames/s and the two ratios of
  the issue: local:2 / local:1 (target >= 1.7) and the cluster / the plain batch with the same
  number of processes (target >= 0.95).
- ``startup``: where the fixed seconds of a ``--scheduler local:N`` run go (``cli.main``
  with Dask's and rigkit's steps timed, ``--startup-workers N``, default 1), against the
  plain run of the same frames.
- ``memory``: the client's peak RSS for ``--tiny`` counts of tiny frames (8x6 reproject)
  through ``--scheduler tcp://`` (a scheduler and 2 workers as their own processes, so the
  client's RSS is the client's alone).
- ``driver``: the batch driver's own memory (``fit_frames``, a stub worker, empty files) for
  the ``--tiny`` counts: tracemalloc's peak, so what the client holds a frame shows alone.
- ``recording``: ``rigkit fit --bag`` on ``local:2`` end to end, the recording split by time
  range (each task opens it and seeks: the real ``--scheduler``) against chunks written on
  the client (a benchmark-only executor), interleaved, medians of ``--repeats``.

Every figure is printed with the load average; run it on a quiet machine for docs/scale.md.

usage: nice -n 10 .venv/bin/python -u benchmarks/scale.py [--frames 1000] [--tiny 1000,100000]
       [--small 2000] [--rec-frames 120] [--rec-chunk 10] [--repeats 3]
       [--startup-frames 8] [--startup-workers 1] [--work DIR]
       [--parts overhead,startup,scaling,memory,driver,recording]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rigkit import io
from rigkit import synthetic as syn

RIGKIT = [sys.executable, "-m", "rigkit"]


def load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


# --- part 1: the cost of a task ---------------------------------------------------------------


def _noop(config, jobs):
    return [None] * len(jobs)


def _small_frame():
    """A 160x120 mono / 80x60 RealSense reproject frame and its fitter, built once a worker.
    (Kept on the Dask worker: this module travels by value, so its globals are fresh in every
    task and a module-level cache would be rebuilt each time.)"""
    from distributed import get_worker

    worker = get_worker()
    if not hasattr(worker, "_rigkit_small"):
        worker._rigkit_small = {}
    _SMALL = worker._rigkit_small
    if not _SMALL:
        from rigkit.pipeline.fit import make_fitter

        rig = syn.example_rig(mono_size=(160, 120), rs_size=(80, 60))
        scene = syn.default_scene()
        mono, _ = syn.render(scene, rig["mono"])
        R, t = rig.poses["realsense"]
        color, depth = syn.render(scene, rig["realsense"], R, t)
        _SMALL.update(fitter=make_fitter("reproject"), rig=rig.pair("mono", "realsense"))
        _SMALL.update(frame=(mono, color, depth))
        _SMALL["fitter"].fit(mono, color, depth, _SMALL["rig"])  # numba compiled before the clock
    return _SMALL


def _fit_small(config, jobs):
    s = _small_frame()
    for _ in jobs:
        s["fitter"].fit(*s["frame"], s["rig"])
    return [None] * len(jobs)


def _inline(repeats: int = 5, n: int = 100) -> list[float]:
    """Seconds per small frame fitted in a plain loop, ``repeats`` times."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        _fit_small(None, range(n))
        out.append((time.perf_counter() - t0) / n)
    return out


def overhead(args) -> None:
    import cloudpickle

    from rigkit.pipeline import cluster

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import this
    print(f"\n## Per-task overhead (local:2, {load()})\n")
    with cluster.connect("local:2", say=lambda s: None) as client:
        for w in cluster.workers(client):  # every worker warm (its fitter stays there)
            client.submit(_fit_small, None, [0], workers=[w], pure=False).result()
        rt = []
        for _ in range(60):
            t0 = time.perf_counter()
            client.submit(_noop, None, [0], pure=False).result()
            rt.append(time.perf_counter() - t0)
        n = args.small // 2
        t0 = time.perf_counter()
        list(cluster.DaskExecutor(client, chunk=1).map(_noop, None, range(n)))
        per_task = (time.perf_counter() - t0) / n
        print(
            f"- no-op task, one at a time (round trip): median {1e3 * statistics.median(rt):.2f} ms"
        )
        print(f"- no-op tasks, {n} through the executor (2 workers): {1e3 * per_task:.2f} ms each")
        # inline on a worker process (never here: the module travels by value, with _SMALL)
        t_f = statistics.median(client.submit(_inline, pure=False).result())
        ideal = 2 / t_f
        print(f"- small frame (reproject 160x120) inline: {1e3 * t_f:.2f} ms, so 2 workers "
              f"could reach {ideal:.0f} frames/s\n")  # fmt: skip
        print("| frames per task | frames/s | of 2 x inline | overhead per task (ms) |")
        print("| ---: | ---: | ---: | ---: |")
        frames = args.small
        for size in (1, 2, 4, 8, 16, 32, 64):
            t0 = time.perf_counter()
            list(cluster.DaskExecutor(client, chunk=size).map(_fit_small, None, range(frames)))
            fps = frames / (time.perf_counter() - t0)
            # 2 workers: each task's wall time is 2 / fps * size; what is not fitting is overhead
            o = max(0.0, 2 * size / fps - size * t_f)
            print(f"| {size} | {fps:.0f} | {fps / ideal:.2f} | {1e3 * o:.2f} |")
    o_ms = 1e3 * per_task * 2  # a task's cost in worker-seconds, two workers sharing the wall
    need = max(1, math.ceil(o_ms / (0.05 * 1e3 * t_f)))
    print(f"\nbreak-even (task overhead under 5 % of its work): chunk >= overhead / (0.05 x "
          f"frame time); at {o_ms:.1f} ms per task that is {o_ms / 50:.2f} s of work per task, "
          f"{need} frames of {1e3 * t_f:.1f} ms")  # fmt: skip


# --- part 2: throughput on real-size frames ---------------------------------------------------


def frame_files(d: Path, n: int, mono_size, rs_size, method: str) -> list[str]:
    """``n`` frames as hard links (copies when tiny) of one rendered frame (m/, c/, d/ and a
    rig): the same bytes each time, so the figures measure the pipeline, not a disk full of
    copies."""
    one = d / "one"
    if not one.is_dir():
        one.mkdir(parents=True)
        rig = syn.example_rig(mono_size=mono_size, rs_size=rs_size)
        scene = syn.default_scene()
        mono, _ = syn.render(scene, rig["mono"])
        R, t = rig.poses["realsense"]
        color, depth = syn.render(scene, rig["realsense"], R, t)
        rig.save(one / "rig.yaml")
        io.write_image(one / "m.png", mono)
        io.write_image(one / "c.png", color)
        io.write_depth(one / "d.png", depth)
    frames = d / f"n{n}"
    if not frames.is_dir():
        for k in "mcd":
            (frames / k).mkdir(parents=True)
            src = one / f"{k}.png"
            # tiny files are copied: ext4 allows 65,000 links to one file
            put = shutil.copyfile if src.stat().st_size < 65536 else os.link
            for i in range(n):
                put(src, frames / k / f"{i:06d}.png")
    argv = ["fit", "--method", method, "--image", str(frames / "m"), "--depth", str(frames / "d")]
    if method == "feature":
        return argv + ["--color", str(frames / "c")]
    return argv + ["--rig", str(one / "rig.yaml")]


def timed(argv_list: list[list[str]], outs: list[Path]) -> tuple[float, float]:
    """Run the commands at once (one process each, each paying its own start); (seconds from
    their start to the last output written, seconds until the last process ended). The last
    output is the newest file under ``outs`` (the record and the manifest are written after
    every frame), so a cluster's shutdown and an interpreter's exit count in neither run."""
    t0_wall, t0 = time.time(), time.perf_counter()
    procs = [subprocess.Popen(RIGKIT + a, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for a in argv_list]  # fmt: skip
    for p, a in zip(procs, argv_list, strict=True):
        out, err = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"rigkit {' '.join(a)} failed ({p.returncode}):\n{err[-2000:]}")
    ended = time.perf_counter() - t0
    last = max(f.stat().st_mtime for o in outs for f in o.rglob("*") if f.is_file())
    return last - t0_wall, ended


def scaling(args, work: Path) -> None:
    """The issue's two scaling targets, each run from the command's start to its last output
    (so the plain run with 2 processes pays both processes' start, as the cluster pays its
    own): local:2 / local:1 >= 1.7 and the cluster >= 0.95x the plain batch with as many
    processes. Prints PASS / FAIL for each."""
    n = args.frames
    base = frame_files(work / "big", n, (1920, 1080), (640, 480), "feature")
    half = frame_files(work / "big", n // 2, (1920, 1080), (640, 480), "feature")
    other = half if n % 2 == 0 else frame_files(work / "big", n - n // 2, (1920, 1080),
                                                (640, 480), "feature")  # fmt: skip
    out = work / "big" / "out"
    runs = {
        "plain, 1 process": [base + ["--out", str(out / "p1")]],
        "plain, 2 processes (half each)": [
            half + ["--out", str(out / "p2a")],
            other + ["--out", str(out / "p2b")],
        ],
        "--scheduler local:1": [base + ["--out", str(out / "c1"), "--scheduler", "local:1"]],
        "--scheduler local:2": [base + ["--out", str(out / "c2"), "--scheduler", "local:2"]],
    }
    print(f"\n## {n} frames, feature, 1920x1080 mono + 640x480 RealSense ({load()} at start)\n")
    print("| run | seconds to the last output | frames/s | seconds to exit |")
    print("| --- | ---: | ---: | ---: |")
    fps = {}
    for name, argv_list in runs.items():
        outs = [Path(a[a.index("--out") + 1]) for a in argv_list]
        seconds, ended = timed(argv_list, outs)
        fps[name] = n / seconds
        print(f"| {name} | {seconds:.1f} | {fps[name]:.2f} | {ended:.1f} |")
        shutil.rmtree(out, ignore_errors=True)
    r2 = fps["--scheduler local:2"] / fps["--scheduler local:1"]
    r_c1 = fps["--scheduler local:1"] / fps["plain, 1 process"]
    r_c2 = fps["--scheduler local:2"] / fps["plain, 2 processes (half each)"]

    def verdict(r, target):
        return f"{r:.2f}x (target >= {target}: {'PASS' if r >= target else 'FAIL'})"

    print(f"\nlocal:2 / local:1 = {verdict(r2, 1.7)}")
    print(f"cluster / plain, 1 process = {verdict(r_c1, 0.95)}")
    print(f"cluster / plain, 2 processes = {verdict(r_c2, 0.95)}")
    print(f"{load()} at the end")


def startup(args, work: Path) -> None:
    """Where a ``--scheduler local:N`` run's fixed seconds go: ``--startup-frames`` feature
    frames through ``cli.main`` in a child process, with Dask's and rigkit's steps timed from
    the command's start (a child so that ``distributed`` is not imported yet)."""
    base = frame_files(work / "big", args.startup_frames, (1920, 1080), (640, 480), "feature")
    code = """
import sys, time
T0 = time.perf_counter()
def mark(what):
    print(f"| {what} | {time.perf_counter() - T0:.2f} |", flush=True)
def main():
    from rigkit import cli
    from rigkit.pipeline import cluster
    real = {k: getattr(cluster, k) for k in ("connect", "check_paths", "_result", "sweep",
                                             "distributed", "serve_dashboard")}
    import contextlib
    def distributed():
        if "distributed" in sys.modules:
            return real["distributed"]()
        mark("import distributed starts (its thread)")
        dd = real["distributed"]()
        mark("import distributed done")
        import distributed.nanny as N
        start = N.Nanny.start_unsafe
        async def nanny(self):
            mark("a nanny spawns its worker process")
            up = await start(self)
            mark("its worker is up (imported distributed and the preload)")
            return up
        N.Nanny.start_unsafe = nanny
        return dd
    def serve_dashboard(client):
        thread = real["serve_dashboard"](client)
        def watch():
            thread.join()
            mark("the dashboard's bokeh app attached (its thread)")
        import threading
        threading.Thread(target=watch, daemon=True).start()
        return thread
    cluster.distributed, cluster.serve_dashboard = distributed, serve_dashboard
    @contextlib.contextmanager
    def connect(*a, **k):
        mark("connecting starts (its thread: importing distributed)")
        with real["connect"](*a, **k) as c:
            mark("cluster up, workers connected")
            yield c
        mark("cluster shut down")
    ready = cluster.DaskExecutor.ready
    def waits(self):
        mark("the stage has planned its frames; waits for the cluster")
        ready(self)
    cluster.DaskExecutor.ready = waits
    def check_paths(*a, **k):
        mark("the path check starts")
        real["check_paths"](*a, **k)
        mark("path check done, first chunks submitted")
    n = []
    def result(*a, **k):
        r = real["_result"](*a, **k)
        n.append(1)
        if len(n) <= 2:
            mark(f"chunk {len(n)} back ({r[1]:.2f} s on its worker, {len(r[0])} frame(s))")
        return r
    def sweep(*a, **k):
        mark("last chunk back; sweep")
        return real["sweep"](*a, **k)
    cluster.connect, cluster.check_paths, cluster._result, cluster.sweep = (
        connect, check_paths, result, sweep)
    rc = cli.main(sys.argv[1:])
    mark(f"command returns {rc}")
if __name__ == "__main__":
    main()
"""
    script = work / "startup.py"
    script.write_text(code)
    print(f"\n## Start-up of --scheduler local:{args.startup_workers}, {args.startup_frames} "
          f"feature frames ({load()})\n")  # fmt: skip
    print("| step | seconds from the command's start |")
    print("| --- | ---: |")
    argv = base + ["--out", str(work / "st_c"), "--scheduler", f"local:{args.startup_workers}"]
    r = subprocess.run([sys.executable, str(script), *argv], capture_output=True, text=True)
    print("\n".join(ln for ln in r.stdout.splitlines() if ln.startswith("|")))
    t0 = time.perf_counter()
    subprocess.run(RIGKIT + base + ["--out", str(work / "st_p")], capture_output=True, check=True)
    print(f"\nthe plain run of the same frames, one process: {time.perf_counter() - t0:.2f} s "
          f"to its exit; {load()}")  # fmt: skip


# --- part 3: the client's memory --------------------------------------------------------------

# VmHWM, the peak RSS of this process image: getrusage's ru_maxrss would carry the parent's
# peak across fork + exec on Linux
CLIENT = (
    "import sys; from rigkit import cli; rc = cli.main(sys.argv[1:]); "
    "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')][0]; "
    "print('MAXRSS', hwm.split()[1], file=sys.stderr); sys.exit(rc)"
)


def memory(args, work: Path) -> None:
    dask = Path(sys.executable).with_name("dask")
    d = work / "tiny"
    info = d / "scheduler.json"
    d.mkdir(parents=True, exist_ok=True)
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(info)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        while not info.exists() or not info.read_text().strip():
            time.sleep(0.2)
        time.sleep(0.3)
        import json

        address = json.loads(info.read_text())["address"]
        for i in range(2):
            procs.append(subprocess.Popen(
                [str(dask), "worker", address, "--nthreads", "1", "--name", f"w{i}",
                 "--no-dashboard", "--host", "127.0.0.1"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))  # fmt: skip
        print(f"\n## Client memory, tiny frames (8x6 reproject), tcp scheduler + 2 workers "
              f"({load()})\n")  # fmt: skip
        print("| frames | plain run: s | plain: peak RSS (MiB) | --scheduler: s | "
              "--scheduler: client peak RSS (MiB) |")  # fmt: skip
        print("| ---: | ---: | ---: | ---: | ---: |")
        for n in args.tiny:
            argv = frame_files(d, n, (8, 6), (8, 6), "reproject")
            cells = []
            for extra in ([], ["--scheduler", address]):
                t0 = time.perf_counter()
                cmd = [sys.executable, "-c", CLIENT, *argv, "--out", str(d / "out"), *extra]
                r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
                if r.returncode != 0:
                    raise SystemExit(f"tiny run of {n} frames failed:\n{r.stderr[-2000:]}")
                rss = int(r.stderr.rsplit("MAXRSS", 1)[1].split()[0]) / 1024
                cells += [f"{time.perf_counter() - t0:.1f}", f"{rss:.0f}"]
                shutil.rmtree(d / "out", ignore_errors=True)
            print(f"| {n} | {' | '.join(cells)} |")
            shutil.rmtree(d / f"n{n}", ignore_errors=True)
    finally:
        for p in reversed(procs):
            p.kill()
            p.wait()


def driver(args, work: Path) -> None:
    """The batch driver's own memory (``fit_frames`` with a stub worker: no reading, no
    fitting, empty files): tracemalloc's peak for each ``--tiny`` count, in this process."""
    import tracemalloc

    from rigkit.pipeline import batch, fit_frames, fit_worker

    def stub(self, job, frame=None):
        return batch.row(job, self.config.digest, "ok", None, {}, {"coverage": 1.0})

    real, fit_worker.FitWorker.process = fit_worker.FitWorker.process, stub
    syn.example_rig(mono_size=(8, 6), rs_size=(8, 6)).save(work / "stub_rig.yaml")
    print(f"\n## The driver's memory, stub worker, tracemalloc peak ({load()})\n")
    print("| frames | seconds | peak (MB) | bytes a frame over the first row |")
    print("| ---: | ---: | ---: | ---: |")
    first = None
    try:
        for n in args.tiny:
            d = work / f"stub{n}"
            for k in "md":
                (d / k).mkdir(parents=True)
                for i in range(n):
                    (d / k / f"{i:06d}.png").touch()
            tracemalloc.start()
            base = tracemalloc.get_traced_memory()[0]
            t0 = time.perf_counter()
            fit_frames("reproject", d / "m", d / "d", d / "o", rig=work / "stub_rig.yaml")
            seconds = time.perf_counter() - t0
            peak = tracemalloc.get_traced_memory()[1] - base
            tracemalloc.stop()
            first = first or (n, peak)
            per = (peak - first[1]) / (n - first[0]) if n != first[0] else 0.0
            print(f"| {n} | {seconds:.1f} | {peak / 1e6:.2f} | {per:.0f} |")
            shutil.rmtree(d)
    finally:
        fit_worker.FitWorker.process = real


# --- part 4: a recording's frames to the workers ----------------------------------------------


def _fit_npz(config, jobs):
    """A task of the client-side variant: the chunk's colour and depth from the .npz the
    client wrote (``source["npz"]``), fitted and written by the worker's BagWorker."""
    from types import SimpleNamespace

    from rigkit.pipeline.batch import worker_for

    worker = worker_for(config)
    direct = config.params["play"]["direct"]
    with np.load(jobs[0].source["npz"]) as z:
        arrays = {k: z[k] for k in z.files}
    rows = []
    for i, job in enumerate(jobs):
        color = arrays.get(f"c{i}")
        fr = SimpleNamespace(aligned=True, depth=arrays[f"d{i}"], color=color)
        rows.append(worker._one(job, fr, direct))
    return rows


class ClientChunks:
    """The other design, for the benchmark only: the client plays (and aligns) the whole
    recording once and writes each chunk's colour and depth (.npz, uncompressed) to storage
    the workers share; a task reads its chunk instead of seeking. The same seam as the real
    executor: ``executor(config, jobs) -> rows`` (here ``DaskExecutor.map`` with its
    ``prepare`` hook writing each chunk just before it is submitted)."""

    def __init__(self, client, chunk: int, work: Path):
        from rigkit.pipeline import cluster

        self.ex, self.work = cluster.DaskExecutor(client, chunk=chunk), work
        self.write_s = 0.0

    def __call__(self, config, jobs):
        from dataclasses import replace

        from rigkit.fit.align import depth_aligner
        from rigkit.io.realsense import open_recording

        play = config.params["play"]
        rec = open_recording(play["path"])
        frames = rec.frames(align=play["align"], rig=play["rig"], color=not play["direct"],
                            max_skew_ms=play["depth_skew"], max_depth=config.params["max_depth"],
                            aligner=depth_aligner())  # fmt: skip
        count = [0]
        current = [None]

        def prepare(part):
            t0 = time.perf_counter()
            arrays = {}
            for i, job in enumerate(part):
                want = (job.source["frame"], job.source["t"])
                fr = current[0]
                while fr is None or (fr.frame_number, fr.timestamp) != want:
                    fr = current[0] = next(frames)
                arrays[f"d{i}"] = fr.depth
                if fr.color is not None:
                    arrays[f"c{i}"] = fr.color
            path = self.work / f"chunk{count[0]}.npz"
            count[0] += 1
            np.savez(path, **arrays)
            self.write_s += time.perf_counter() - t0
            return [replace(j, source={**j.source, "npz": str(path)}) for j in part]

        try:
            yield from self.ex.map(_fit_npz, config, list(jobs), prepare)
        finally:
            frames.close()


def recording(args, work: Path) -> None:
    """``rigkit fit --bag`` on ``local:2``, end to end, both designs on the same warm cluster
    and recording: split by time range (each task seeks, the real ``--scheduler``) against
    chunks written on the client (:class:`ClientChunks`), and the plain run for reference."""
    import cloudpickle

    from rigkit.io.realsense_record import write_bag
    from rigkit.pipeline import cluster, fit_recording

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # workers cannot import this
    n, per_task = args.rec_frames, args.rec_chunk
    rig = syn.example_rig(mono_size=(640, 480), rs_size=(640, 480))
    scene = syn.default_scene()
    mono, _ = syn.render(scene, rig["mono"])
    R, t = rig.poses["realsense"]
    color, depth = syn.render(scene, rig["realsense"], R, t)
    path = work / "rec.db3"
    frames = ({"color": color, "depth": depth * (1 + 0.001 * i)} for i in range(n))
    write_bag(path, frames, rig["realsense"], rig["realsense"], pace_s=0.03)  # the recorder drops
    monos = work / "rec_mono"
    monos.mkdir()
    for i in range(n):  # write_bag's default times: 1000 + i * 1000 / 30 ms
        io.write_image(monos / f"{1000 + i * 1000 / 30 + 2:.3f}.png", mono)
    rig.save(work / "rec_rig.yaml")
    kw = {"rig": str(work / "rec_rig.yaml")}
    from rigkit.io.realsense import Recording

    play = {}
    for decode in (False, True, False, True):
        t0 = time.perf_counter()
        with Recording(path) as rec:
            got = sum(1 for _ in rec.frames(decode=decode))
        play.setdefault(decode, []).append((time.perf_counter() - t0) / got)
    seeks = []
    for k in range(3):
        t0 = time.perf_counter()
        it = Recording(path).frames(start_ms=1000.0 * (k + 1) * n / 120)
        next(it)
        it.close()
        seeks.append(time.perf_counter() - t0)
    print(f"\n- playing the recording on one core: {1e3 * min(play[False]):.1f} ms a frame "
          f"reading only times and numbers (the client's pairing), {1e3 * min(play[True]):.1f} "
          f"ms decoding the pixels; open + seek + first frame: median "
          f"{1e3 * statistics.median(seeks):.0f} ms ({load()})")  # fmt: skip
    print(f"\n## Recordings: {n} mono frames + a {n}-frame 640x480 colour + depth recording, "
          f"reproject, local:2, {per_task} frames a task ({load()})\n")  # fmt: skip
    print("| run | seconds | frames/s |")
    print("| --- | ---: | ---: |")
    times: dict = {}
    with cluster.connect("local:2", say=lambda s: None) as client:
        runs = {
            "plain (one process)": lambda: None,
            "split by time range (--scheduler)": lambda: cluster.DaskExecutor(client, per_task),
            "chunks written on the client": lambda: ClientChunks(client, per_task, work),
        }
        for rep in range(args.repeats):
            for name, make in runs.items():
                out = work / "rec_out"
                shutil.rmtree(out, ignore_errors=True)
                ex = make()
                t0 = time.perf_counter()
                run = fit_recording("reproject", monos, path, out, executor=ex, **kw)
                times.setdefault(name, []).append(time.perf_counter() - t0)
                if rep == 0 and isinstance(ex, ClientChunks):
                    client_write = ex.write_s
                assert len(run.written) > 0.9 * n, len(run.written)
    for name, ts in times.items():
        sec = statistics.median(ts)
        print(f"| {name} | {sec:.2f} | {n / sec:.1f} |")
    a = statistics.median(times["split by time range (--scheduler)"])
    b = statistics.median(times["chunks written on the client"])
    print(f"\nsplit by time range / chunks from the client: {b / a:.2f}x the frames per second "
          f"(medians of {args.repeats}); the client spent {client_write:.2f} s playing and "
          f"writing chunks in the first client-side run; {load()} at the end")  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000, help="frames of the scaling part")
    ap.add_argument("--tiny", default="1000,100000", help="frame counts of the memory part")
    ap.add_argument("--small", type=int, default=2000, help="frames per chunk size (overhead)")
    ap.add_argument("--rec-frames", type=int, default=120, help="frames of the recording part")
    ap.add_argument("--startup-frames", type=int, default=8, help="frames of the startup part")
    ap.add_argument("--startup-workers", type=int, default=1, help="local:N of the startup part")
    ap.add_argument("--rec-chunk", type=int, default=10, help="frames a task (recording part)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each (recording part)")
    ap.add_argument("--parts", default="overhead,scaling,memory,recording")
    ap.add_argument("--work", type=Path, help="scratch folder (default: a temporary one)")
    args = ap.parse_args()
    args.tiny = [int(x) for x in args.tiny.split(",")]
    parts = args.parts.split(",")
    with tempfile.TemporaryDirectory(dir=args.work) as tmp:
        work = Path(tmp)
        print(f"rigkit benchmarks/scale.py on {os.cpu_count()} cores; {load()}")
        if "overhead" in parts:
            overhead(args)
        if "startup" in parts:
            startup(args, work)
        if "scaling" in parts:
            scaling(args, work)
        if "memory" in parts:
            memory(args, work)
        if "driver" in parts:
            driver(args, work)
        if "recording" in parts:
            recording(args, work)
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
