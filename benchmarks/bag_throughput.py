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
from rigkit.fit.base import rig_for_fit  # noqa: E402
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
    rig = rig_for_fit(Rig.load(data["rig"]))
    fitter = FITTERS["reproject"]()
    monos = sorted(data["mono"].glob("*.png"))
    out = Path(tempfile.mkdtemp(dir=folder))
    t0 = time.perf_counter()
    cfg = rs.config()
    cfg.enable_device_from_file(str(folder / bag), repeat_playback=False)
    pipe = rs.pipeline()
    profile = pipe.start(cfg)
    profile.get_device().as_playback().set_real_time(False)
    align = rs.align(rs.stream.color)
    seen, n = set(), 0
    while True:
        ok, fs = pipe.try_wait_for_frames(500)
        if not ok:
            break
        c = fs.get_color_frame()
        if not c or not fs.get_depth_frame() or c.get_frame_number() in seen:
            continue
        seen.add(c.get_frame_number())
        d = align.process(fs).get_depth_frame()
        z = np.asanyarray(d.get_data()).astype(np.float32) * np.float32(d.get_units())
        z[z == 0] = np.nan
        path = monos[min(n, len(monos) - 1)]  # frames are 1:1 here, in order
        res = fitter.fit(read_image(path), None, z, rig)
        write_depth(out / path.name, res.depth)
        n += 1
    pipe.stop()
    return time.perf_counter() - t0 - 0.5, n  # minus the final timeout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--mono", default="640x480", help="mono camera size WxH")
    args = ap.parse_args()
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
