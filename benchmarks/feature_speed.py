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


def reference_blocks(mono, color, repeat: int) -> dict:
    """The issue's building blocks timed now (it quotes SIFT 92, SLIC 110, resize 23 ms)."""
    grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
    sift = cv2.SIFT_create()

    def slic():
        sp = cv2.ximgproc.createSuperpixelSLIC(color, cv2.ximgproc.SLIC, 20, 10.0)
        sp.iterate(10)

    return {
        "SIFT 640x480 (issue: 92 ms)": median_ms(lambda: sift.detectAndCompute(grey, None), repeat),
        "SLIC 10 it 640x480 (issue: 110 ms)": median_ms(slic, repeat),
        "INTER_AREA 4384x3288->640x480 (issue: 23 ms)": median_ms(
            lambda: cv2.resize(mono, (640, 480), interpolation=cv2.INTER_AREA), repeat
        ),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--presets", default="robust,paper")
    a = p.parse_args(argv)
    mono, color, depth = frames()
    print(
        f"cv2 threads: {cv2.getNumThreads()}; mono {mono.shape[1]}x{mono.shape[0]}, "
        f"RealSense {color.shape[1]}x{color.shape[0]}"
    )
    ref = reference_blocks(mono, color, max(3, a.repeat // 2))
    for k, v in ref.items():
        print(f"  {k:48s} {v:7.1f} ms now")
    clock = np.mean([ref[k] / q for k, q in zip(ref, (92.0, 110.0, 23.0), strict=True)])
    print(f"  this machine is now {clock:.2f}x the issue's timings")
    for preset in a.presets.split(","):
        fitter = FITTERS["feature"](preset=preset)
        stages: dict[str, list[float]] = {}
        wall = []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            res = fitter.fit(mono, color, depth)
            wall.append(time.perf_counter() - t0)
            for k, v in res.info["timings"].items():
                stages.setdefault(k, []).append(v)
        print(f"\npreset {preset} (median of {a.repeat}):")
        for k, v in stages.items():
            print(f"  {k:12s} {1000 * np.median(v):7.1f} ms")
        w = 1000 * np.median(wall)
        print(f"  {'end to end':12s} {w:7.1f} ms   (in the issue's clock: {w / clock:.1f} ms)")
        print(
            f"  coverage {np.isfinite(res.depth).mean():.3f}, "
            f"matches {res.info['matches_with_depth']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
