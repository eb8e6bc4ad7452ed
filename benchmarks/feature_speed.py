"""Time of each stage of ``rigkit fit --method feature`` for one 4384x3288 mono image and a
640x480 RealSense frame (the paper's own camera pair), for each preset.

The frames are the Middlebury 2014 motorcycle pair cropped to 4:3, the left view enlarged to
4384x3288 as the mono image and the right view at 640x480 as the RealSense. The same run also
times the building blocks quoted in the issue (SIFT at 640x480, SLIC with 10 iterations, the
INTER_AREA resize of 4384x3288), so that figures taken on a busy shared machine can be read as
ratios against those.

usage: .venv/bin/python benchmarks/feature_speed.py [--repeat 7] [--presets robust,paper]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from rigkit.datasets import load_scene
from rigkit.fit import FITTERS


def frames():
    """(mono 3288 x 4384 x 3 uint8, rs colour 480 x 640 x 3 uint8, rs depth 480 x 640 float32)."""
    s = load_scene("motorcycle")
    h, w = s.left.shape[:2]
    cw = round(h * 4 / 3)
    x0 = (w - cw) // 2
    mono = cv2.resize(s.left[:, x0 : x0 + cw], (4384, 3288), interpolation=cv2.INTER_CUBIC)
    color = cv2.resize(s.right[:, x0 : x0 + cw], (640, 480), interpolation=cv2.INTER_AREA)
    depth = cv2.resize(s.depth_right[:, x0 : x0 + cw], (640, 480), interpolation=cv2.INTER_NEAREST)
    return mono, color, depth.astype(np.float32)


def median_ms(f, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return 1000 * float(np.median(ts))


def reference_blocks(mono, color):
    """The issue's building blocks as (name, quoted ms, function): SIFT 92, SLIC 110, resize 23."""
    grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
    sift = cv2.SIFT_create()

    def slic():
        sp = cv2.ximgproc.createSuperpixelSLIC(color, cv2.ximgproc.SLIC, 20, 10.0)
        sp.iterate(10)

    return [
        ("SIFT 640x480", 92.0, lambda: sift.detectAndCompute(grey, None)),
        ("SLIC 10 it 640x480", 110.0, slic),
        (
            "INTER_AREA 4384x3288->640x480",
            23.0,
            lambda: cv2.resize(mono, (640, 480), interpolation=cv2.INTER_AREA),
        ),
    ]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--repeat", type=int, default=9)
    p.add_argument("--presets", default="robust,paper")
    a = p.parse_args(argv)
    mono, color, depth = frames()
    print(
        f"cv2 threads: {cv2.getNumThreads()}; mono {mono.shape[1]}x{mono.shape[0]}, "
        f"RealSense {color.shape[1]}x{color.shape[0]}"
    )
    refs = reference_blocks(mono, color)
    fitters = {preset: FITTERS["feature"](preset=preset) for preset in a.presets.split(",")}
    for f in fitters.values():
        f.fit(mono, color, depth)  # warm-up
    stages = {p: {} for p in fitters}
    wall = {p: [] for p in fitters}
    clocks, ref_ms = [], {name: [] for name, _, _ in refs}
    # interleaved: each round times the reference blocks and then every preset, so that the
    # machine's speed (shared, busy) is measured in the same seconds as the method
    for _ in range(a.repeat):
        ratios = []
        for name, quoted, f in refs:
            t = median_ms(f, 1)
            ref_ms[name].append(t)
            ratios.append(t / quoted)
        clocks.append(float(np.mean(ratios)))
        for preset, fitter in fitters.items():
            t0 = time.perf_counter()
            res = fitter.fit(mono, color, depth)
            wall[preset].append(1000 * (time.perf_counter() - t0))
            for k, v in res.info["timings"].items():
                stages[preset].setdefault(k, []).append(1000 * v)
    for name, quoted, _ in refs:
        print(f"  {name:32s} {np.median(ref_ms[name]):7.1f} ms now (issue: {quoted:.0f} ms)")
    clock = np.array(clocks)
    print(f"  this machine now runs at {np.median(clock):.2f}x the issue's timings")
    for preset in fitters:
        w = np.array(wall[preset])
        print(f"\npreset {preset} (median of {a.repeat}):")
        for k, v in stages[preset].items():
            print(f"  {k:12s} {np.median(v):7.1f} ms")
        print(f"  {'end to end':12s} {np.median(w):7.1f} ms measured")
        print(f"  {'':12s} {np.median(w / clock):7.1f} ms in the issue's clock (target 150)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
