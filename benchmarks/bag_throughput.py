"""Throughput of RealSense recordings through `rigkit fit --method reproject --bag`.

A 100-frame 640x480 recording (rosbag2 .db3, written by pyrealsense2's own recorder from a
software_device) is generated into a temporary folder, with 100 mono frames and their
timestamps.csv, then played through the CLI entry point exactly as a user runs it:

    rigkit fit --method reproject --rig rig.yaml --bag rec.db3 --image mono/ --out out/

Rows (frames per second of fitted mono depth written to disk, median of --repeat runs):
  registered   depth recorded already in the colour grid (no alignment)
  rs.align     depth camera 15 mm / 1.5 deg from colour, aligned by librealsense's rs.align
  depth cam    the same recording, default --bag-align auto: reproject takes the depth camera
               straight into the mono camera (one resampling, no rs.align)
and, for reference, playback alone (Recording.frames) and the peer a user writes by hand:
rs.pipeline + enable_device_from_file + set_real_time(False) + rs.align + the same fitter,
reading each mono PNG and writing each output PNG in turn (the same I/O as the CLI); it also
reports how many of the 100 frames it delivered.

Run: .venv/bin/python benchmarks/bag_throughput.py [--frames 100] [--repeat 3] [--mono 640x480]
Target (issue 7): at least 30 fps on 2 cores.

--long (issue 12): a long real-like recording, 1280x720 depth + 1920x1080 colour at 30 fps
(--frames, default 300), written by pyrealsense2's recorder from a software_device and fed with
the REAL D435 depth frames of ../shared/data/realsense/single_depth_color_640x480.bag (its two
depth frames upsampled nearest-neighbour to 1280x720, so every hole stays a hole, then shifted
by a few pixels and scaled by up to 0.5 % per frame) and its colour frame upsampled to
1920x1080. The depth camera sits at the recording's own factory pose (14.3 mm from colour).
The mono camera is the colour camera itself, so both routes write the same 1920x1080 grid:
  rigkit   open_recording + frames(color=False) + the reproject fitter, depth camera straight
           into the mono camera (all threads, and --set threads=1)
  peer     rs.pipeline + enable_device_from_file + set_real_time(False) + rs.align(color)
Rows are interleaved (round robin) and reported as medians; "open" is the time from nothing
to the first frame in hand (rigkit: open_recording + first depth frame; peer: pipeline start +
first frameset).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rigkit import _deps, cli  # noqa: E402
from rigkit import synthetic as syn  # noqa: E402
from rigkit.camera import Camera  # noqa: E402
from rigkit.fit import FITTERS  # noqa: E402
from rigkit.io import read_image, write_depth, write_image  # noqa: E402
from rigkit.io.realsense import Recording  # noqa: E402
from rigkit.io.realsense_record import write_bag  # noqa: E402
from rigkit.rig import Rig  # noqa: E402

W, H = 640, 480


def _rot_y(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def make_data(folder: Path, n: int, mono_size) -> dict:
    """Two recordings (registered / offset depth), mono frames, timestamps and the rig."""
    color = Camera(W, H, [[615.0, 0, 319.5], [0, 615.0, 239.5], [0, 0, 1]])
    depth = Camera(W, H, [[385.0, 0, 320.2], [0, 385.0, 240.1], [0, 0, 1]])
    depth_pose = (_rot_y(1.5), np.array([-0.015, 0.0, 0.0]))
    rig = syn.example_rig(mono_size=mono_size, rs_size=(W, H))
    rig = Rig(
        {"mono": rig["mono"], "realsense": color},
        {"realsense": rig.poses["realsense"]},
        "mono",
    )
    rig.save(folder / "rig.yaml")
    scene = syn.default_scene()
    R, t = rig.poses["realsense"]
    mono, _ = syn.render(scene, rig["mono"])
    img, z_color = syn.render(scene, color, R, t)
    Rd = depth_pose[0] @ R
    td = depth_pose[0] @ t + depth_pose[1]
    _, z_depth = syn.render(scene, depth, Rd, td)
    rng = np.random.default_rng(0)
    mono_dir = folder / "mono"
    rows = ["file,timestamp_ms"]
    reg, off = [], []
    for i in range(n):
        ts = 1000.0 + i * 1000.0 / 30
        noise = rng.normal(0, 0.002, (H, W)).astype(np.float32)
        reg.append({"color": img, "depth": z_color + noise, "timestamp": ts})
        off.append({"color": img, "depth": z_depth + noise, "timestamp": ts})
        write_image(mono_dir / f"{i:06d}.png", mono)
        rows.append(f"{i:06d}.png,{ts + 2.0}")
    (mono_dir / "timestamps.csv").write_text("\n".join(rows) + "\n")
    write_bag(folder / "registered.db3", reg, color, depth_units=0.001)
    write_bag(folder / "offset.db3", off, color, depth, depth_pose, depth_units=0.001)
    return {"rig": folder / "rig.yaml", "mono": mono_dir, "n": n}


def run_cli(folder: Path, data: dict, bag: str, align: str) -> tuple[float, int]:
    out = Path(tempfile.mkdtemp(dir=folder))
    argv = ["fit", "--method", "reproject", "--rig", str(data["rig"]), "--bag", str(folder / bag)]
    argv += ["--image", str(data["mono"]), "--out", str(out), "--bag-align", align]
    t0 = time.perf_counter()
    code = cli.main(argv)
    dt = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(f"rigkit fit failed ({code})")
    return dt, len(list(out.glob("*.png")))


def run_playback(folder: Path, bag: str, align: str) -> tuple[float, int]:
    t0 = time.perf_counter()
    with Recording(folder / bag) as rec:
        n = sum(1 for _ in rec.frames(align=align))
    return time.perf_counter() - t0, n


def run_peer(folder: Path, data: dict, bag: str) -> tuple[float, int]:
    """What a user writes today: pipeline playback, rs.align, then the same fitter."""
    rs = _deps.realsense()
    rig = Rig.load(data["rig"]).pair()
    fitter = FITTERS["reproject"]()
    monos = sorted(data["mono"].glob("*.png"))
    out = Path(tempfile.mkdtemp(dir=folder))
    t0 = time.perf_counter()
    n = 0
    for z in pipeline_aligned(rs, folder / bag):
        path = monos[min(n, len(monos) - 1)]  # frames are 1:1 here, in order
        res = fitter.fit(read_image(path), None, z, rig)
        write_depth(out / path.name, res.depth)
        n += 1
    return time.perf_counter() - t0 - 0.5, n  # minus the final timeout


def pipeline_aligned(rs, path: Path):
    """The peer's loop: pipeline playback + rs.align, depth in metres once per colour frame;
    it ends after a 0.5 s wait for a frameset that does not come."""
    cfg = rs.config()
    cfg.enable_device_from_file(str(path), repeat_playback=False)
    pipe = rs.pipeline()
    profile = pipe.start(cfg)
    profile.get_device().as_playback().set_real_time(False)
    align = rs.align(rs.stream.color)
    seen = set()
    try:
        while True:
            ok, fs = pipe.try_wait_for_frames(500)
            if not ok:
                return
            c = fs.get_color_frame()
            if not c or not fs.get_depth_frame() or c.get_frame_number() in seen:
                continue
            seen.add(c.get_frame_number())
            d = align.process(fs).get_depth_frame()
            z = np.asanyarray(d.get_data()).astype(np.float32) * np.float32(d.get_units())
            z[z == 0] = np.nan
            yield z
    finally:
        pipe.stop()


LONG_DEPTH = Camera(1280, 720, [[640.8, 0, 643.9], [0, 640.8, 361.2], [0, 0, 1]])
LONG_COLOR = Camera(1920, 1080, [[1379.8, 0, 959.9], [0, 1380.3, 538.2], [0, 0, 1]])


def make_long(folder: Path, n: int, holes: float | None = None, pace: float = 0.05) -> Path:
    """The long recording (see the module docstring), streamed to disk frame by frame."""
    import cv2

    from rigkit.datasets import find_data_root

    root = find_data_root(REPO)
    if root is None:
        raise SystemExit("--long needs ../shared/data (the real D435 recording)")
    with Recording(root / "realsense/single_depth_color_640x480.bag") as rec:
        factory = rec.rig()
        color = next(rec.frames(align="none")).color
        depths = [f.depth for f in rec.frames(color=False)]
    T = factory.transform("realsense", "realsense_depth")
    big = [
        cv2.resize(np.nan_to_num(z), (1280, 720), interpolation=cv2.INTER_NEAREST) for z in depths
    ]
    img = cv2.resize(color, (1920, 1080), interpolation=cv2.INTER_LINEAR)
    if holes:  # more holes, as blobs (untextured or dark surfaces) over the real frame's own
        rng = np.random.default_rng(0)
        for b in big:
            blobs = cv2.resize(rng.random((18, 32)), (1280, 720), interpolation=cv2.INTER_CUBIC)
            known = b > 0
            need = max(0.0, holes - (1 - known.mean())) / known.mean()
            b[known & (blobs < np.quantile(blobs[known], need))] = 0
    holes = np.mean([np.mean(b == 0) for b in big])

    def frames():
        for i in range(n):
            z = np.roll(big[i % len(big)], i % 5, axis=1) * np.float32(1 + 0.001 * (i % 6))
            z[z == 0] = np.nan
            c = np.roll(img, i % 5, axis=1)
            yield {"color": c, "depth": z, "timestamp": 1000.0 + i * 1000.0 / 30}

    path = folder / "long.db3"
    for _ in range(4):  # the recorder drops frames pushed while it is behind: slow down, retry
        path.unlink(missing_ok=True)
        write_bag(path, frames(), LONG_COLOR, LONG_DEPTH, (T[:3, :3], T[:3, 3]), pace_s=pace)
        kept = _count_depth_frames(path)
        if kept == n:
            break
        print(f"the recorder kept {kept} of {n} frames at {pace * 1000:.0f} ms pacing; again")
        pace *= 2
    else:
        raise SystemExit(f"the recorder kept only {kept} of {n} frames")
    print(f"depth holes {100 * holes:.1f}% (the real frames' own, plus blobs with --holes)")
    return path


def _count_depth_frames(path: Path) -> int:
    from rigkit.io.ros_bag import open_bag

    with open_bag(path) as (conns, messages, _):
        topics = [c for c in conns if "/Depth_0/image/data" in c.topic]
        return sum(1 for _ in messages(topics))


def long_rigkit(path: Path, threads: int) -> tuple[float, int]:
    from rigkit.io.realsense import open_recording

    pair = Rig({"mono": LONG_COLOR, "realsense": LONG_DEPTH}, {"realsense": _LONG_POSE}, "mono")
    fitter = FITTERS["reproject"](threads=threads)
    mono = np.zeros((1080, 1920, 3), np.uint8)
    t0 = time.perf_counter()
    n = 0
    with open_recording(path) as rec:
        for fr in rec.frames(color=False):
            fitter.fit(mono, None, fr.depth, pair)
            n += 1
    return time.perf_counter() - t0, n


def long_peer(path: Path, first_only: bool = False) -> tuple[float, int]:
    rs = _deps.realsense()
    t0 = time.perf_counter()
    n = 0
    frames = pipeline_aligned(rs, path)
    for _ in frames:
        n += 1
        if first_only:
            dt = time.perf_counter() - t0
            frames.close()  # stops the pipeline (not timed: the peer has its frame)
            return dt, n
    return time.perf_counter() - t0 - 0.5, n  # minus the final timeout


def long_open_rigkit(path: Path) -> tuple[float, int]:
    from rigkit.io.realsense import open_recording

    t0 = time.perf_counter()
    with open_recording(path) as rec:
        frames = rec.frames(color=False)
        next(frames)
        dt = time.perf_counter() - t0
        frames.close()
    return dt, 1


def main_long(args) -> None:
    global _LONG_POSE
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        path = make_long(Path(d), args.frames, args.holes)
        mb = path.stat().st_size / 2**20
        print(
            f"wrote {args.frames} frames (1280x720 z16 + 1920x1080 bgr8, {mb:.0f} MiB) in "
            f"{time.perf_counter() - t0:.1f} s (not timed below)"
        )
        with Recording(path) as rec:
            T = rec.rig().transform("realsense", "realsense_depth")
        T = np.linalg.inv(T)  # the mono camera is the colour camera: mono <- depth
        _LONG_POSE = (T[:3, :3], T[:3, 3])
        long_rigkit(path, 0)  # warm-up: numba compile, caches
        rows = [
            ("rigkit playback + reproject, all threads", lambda: long_rigkit(path, 0)),
            ("rigkit playback + reproject, 1 thread", lambda: long_rigkit(path, 1)),
            ("peer pipeline + rs.align", lambda: long_peer(path)),
            ("open: rigkit open_recording + 1st frame", lambda: long_open_rigkit(path)),
            ("open: peer pipeline start + 1st frameset", lambda: long_peer(path, True)),
        ]
        runs = {name: [] for name, _ in rows}
        load = os.getloadavg()[0]
        for _ in range(args.repeat):
            for name, fn in rows:
                runs[name].append(fn())
        med = {}
        print(f"{'path':42s} {'fps':>6s} {'frames':>12s}   runs")
        for name, _ in rows:
            if name.startswith("open"):
                med[name] = statistics.median(dt for dt, _ in runs[name])
                vals = " ".join(f"{1000 * dt:.0f}" for dt, _ in runs[name])
                print(f"{name:42s} {1000 * med[name]:6.0f} ms {'':9s}   {vals} (ms)")
                continue
            fps = [n / dt for dt, n in runs[name]]
            med[name] = statistics.median(fps)
            frames = "/".join(str(n) for _, n in runs[name])
            print(
                f"{name:42s} {med[name]:6.1f} {frames:>12s}   " + " ".join(f"{f:.1f}" for f in fps)
            )
        peer = med["peer pipeline + rs.align"]
        peer_runs = [n / dt for dt, n in runs["peer pipeline + rs.align"]]
        for tag in ("all threads", "1 thread"):
            name = f"rigkit playback + reproject, {tag}"
            mine = med[name]
            paired = [n / dt / p for (dt, n), p in zip(runs[name], peer_runs, strict=True)]
            print(
                f"ratio rigkit ({tag}) / peer fps: {mine / peer:.2f} (target >= 1.0); round by "
                f"round {min(paired):.2f}-{max(paired):.2f}"
            )
        o_mine = med["open: rigkit open_recording + 1st frame"]
        o_peer = med["open: peer pipeline start + 1st frameset"]
        print(f"ratio open time rigkit / peer: {o_mine / o_peer:.2f} (target <= 1.0)")
        print(f"load average before the runs {load:.1f} on {os.cpu_count()} cores")


_LONG_POSE = None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=None, help="default 100 (--long: 300)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--mono", default="640x480", help="mono camera size WxH")
    ap.add_argument("--long", action="store_true", help="the issue-12 long real-like recording")
    ap.add_argument(
        "--holes", type=float, help="--long: blank blobs of depth up to this fraction of holes"
    )
    args = ap.parse_args()
    if args.long:
        args.frames = args.frames or 300
        import logging

        logging.disable(logging.WARNING)
        return main_long(args)
    args.frames = args.frames or 100
    mono_size = tuple(int(v) for v in args.mono.split("x"))
    import logging

    logging.disable(logging.WARNING)
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        t0 = time.perf_counter()
        data = make_data(folder, args.frames, mono_size)
        print(
            f"generated 2 recordings of {args.frames} frames {W}x{H} + mono {args.mono} "
            f"in {time.perf_counter() - t0:.1f} s (not timed below)"
        )
        run_cli(folder, data, "registered.db3", "auto")  # warm-up: numba compile, caches
        load = os.getloadavg()[0]
        rows = [
            (
                "fit --bag, registered depth",
                lambda: run_cli(folder, data, "registered.db3", "auto"),
            ),
            ("fit --bag, rs.align", lambda: run_cli(folder, data, "offset.db3", "rs")),
            ("fit --bag, depth cam -> mono", lambda: run_cli(folder, data, "offset.db3", "auto")),
            ("playback only, registered", lambda: run_playback(folder, "registered.db3", "none")),
            ("playback + rs.align", lambda: run_playback(folder, "offset.db3", "rs")),
            ("peer: pipeline + rs.align + fit", lambda: run_peer(folder, data, "offset.db3")),
        ]
        print(
            f"{'path':34s} {'fps':>6s} {'CPU ms/frame':>12s} {'frames':>12s}   runs (fps)\n"
            "(fps: median wall-clock rate; CPU ms/frame: process CPU time, all threads)"
        )
        results = {}
        runs = {name: [] for name, _ in rows}
        cpus = {name: [] for name, _ in rows}
        for _ in range(args.repeat):  # round robin: a change in load hits every row alike
            for name, fn in rows:
                c0 = time.process_time()
                runs[name].append(fn())
                cpus[name].append(1000 * (time.process_time() - c0) / max(1, runs[name][-1][1]))
        for name, _ in rows:
            runs_, cpu = runs[name], cpus[name]
            fps = [n / dt for dt, n in runs_]
            results[name] = statistics.median(fps)
            frames = "/".join(str(n) for _, n in runs_)
            print(
                f"{name:34s} {results[name]:6.1f} {statistics.median(cpu):12.1f} {frames:>12s}   "
                + " ".join(f"{f:.1f}" for f in fps)
            )
        mine = results["fit --bag, rs.align"]
        peer = results["peer: pipeline + rs.align + fit"]
        print(f"ratio rigkit fit --bag (rs.align) / peer: {mine / peer:.2f}")
        direct = results["fit --bag, depth cam -> mono"]
        worst = min(results["fit --bag, registered depth"], mine, direct)
        verdict = "meets" if worst >= 30 else "misses"
        print(
            f"target 30 fps on 2 cores: {verdict} here (load average before the runs "
            f"{load:.1f}: other processes on the same 2 cores lower the wall-clock rate)"
        )


if __name__ == "__main__":
    main()
