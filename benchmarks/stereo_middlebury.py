"""rigkit stereo against OpenCV's own sample settings, on the Middlebury dev scenes, in one run.

Accuracy: for each dev scene (cones, teddy, art, books, moebius, motorcycle) and each method,
bad-2.0 = share of non-occluded ground-truth pixels whose disparity is off by more than 2 px,
**invalid pixels counted as bad**; the share of invalid pixels; the time per frame (median).
Non-occluded: the 2014 mask for motorcycle; for 2003/2005, a left-right consistency check of
the two ground-truth maps (``rigkit.evaluate.nonoccluded_mask``, 1 px). Every method gets the
same disparity range, the dataset's: 64 (2003 quarter size), 80 (2005 third size), and the
``ndisp`` of motorcycle's calib.txt rounded up to 16.

The baseline is ``samples/python/stereo_match.py``: StereoSGBM (its default mode), window 3,
P1 = 8*3*w^2, P2 = 32*3*w^2, disp12MaxDiff 1, uniquenessRatio 10, speckleWindowSize 100,
speckleRange 32, with blockSize 3 and 5 (the issue's "3 to 5").

Speed: 640x480, 128 disparities, bare ``SGBM_3WAY`` (blockSize 5 as in FACTS.md, and 3 as
balanced uses) against the whole balanced pipeline on a non-rectified rig (remap + disparity +
filter), interleaved in one process so load from other processes hits both alike.

    .venv/bin/python benchmarks/stereo_middlebury.py [--reps 5] [--speed-reps 15]
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import partial

import cv2
import numpy as np

from rigkit.camera import Camera
from rigkit.datasets import DEV_SCENES, load_scene
from rigkit.evaluate import bad_pixel_rate, depth_metrics, nonoccluded_mask
from rigkit.rig import Rig
from rigkit.stereo import StereoPipeline


def sample_matcher(nd: int, bs: int):
    w = 3  # the sample's window_size, which sets P1 and P2
    return cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=nd,
        blockSize=bs,
        P1=8 * 3 * w * w,
        P2=32 * 3 * w * w,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=32,
    )


def sample_disparity(m, left, right) -> np.ndarray:
    d16 = m.compute(left, right)
    d = d16.astype(np.float32) / 16
    d[d16 < m.getMinDisparity() * 16] = np.nan
    return d


def scene_ndisp(scene) -> int:
    """The set's published disparity range (``StereoScene.ndisp``: 64, 80, calib.txt)."""
    return scene.ndisp


def timed(fn, reps: int):
    out = fn()  # warm-up (allocations, OpenCV's thread pool)
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, statistics.median(ts)


def accuracy(reps: int) -> None:
    methods = ["sample bs3", "sample bs5", "fast", "balanced", "quality"]
    table = {m: {} for m in methods}
    moto = {}
    measured = {m: [] for m in ("fast", "balanced", "quality")}
    for name in DEV_SCENES:
        s = load_scene(name)
        mask = (
            s.nocc_left if s.nocc_left is not None else nonoccluded_mask(s.disp_left, s.disp_right)
        )
        nd = scene_ndisp(s)
        runs = {
            f"sample bs{bs}": partial(sample_disparity, sample_matcher(nd, bs), s.left, s.right)
            for bs in (3, 5)
        }
        pipes = {}
        for preset in ("fast", "balanced", "quality"):
            pipes[preset] = StereoPipeline(
                s.rig,
                rectified=True,
                preset=preset,
                options={"min_disparity": 0, "num_disparities": nd},
            )
            runs[preset] = partial(pipes[preset].process, s.left, s.right)
        for method, fn in runs.items():
            out, t = timed(fn, reps)
            disp = out if isinstance(out, np.ndarray) else out.disparity
            r = bad_pixel_rate(disp, s.disp_left, 2.0, mask)
            table[method][name] = (r["bad"], r["invalid"], t)
            if not isinstance(out, np.ndarray):  # how reliable are the measured (unfilled) pixels
                meas = mask & (out.confidence >= 1.0) & np.isfinite(s.disp_left)
                wrong = meas & ~(np.abs(disp - s.disp_left) <= 2.0)
                measured[method].append((meas.sum() / mask.sum(), wrong.sum() / meas.sum()))
            if name == "motorcycle" and not isinstance(out, np.ndarray):
                good = mask & (np.abs(disp - s.disp_left) <= 2.0)
                dm = depth_metrics(out.depth, s.depth_left, mask=good)
                moto[method] = (dm["median_rel"], dm["abs_rel"], good.sum() / mask.sum())
    print("## Accuracy: bad-2.0 on non-occluded pixels (invalid counted as bad)\n")
    print("| method | " + " | ".join(DEV_SCENES) + " | mean | invalid (mean) | ms/frame (mean) |")
    print("|---" * (len(DEV_SCENES) + 4) + "|")
    for m in methods:
        row = table[m]
        bad = [row[n][0] for n in DEV_SCENES]
        inv = statistics.mean(row[n][1] for n in DEV_SCENES)
        ms = 1000 * statistics.mean(row[n][2] for n in DEV_SCENES)
        cells = " | ".join(f"{100 * b:.1f}%" for b in bad)
        print(
            f"| {m} | {cells} | {100 * statistics.mean(bad):.1f}% | {100 * inv:.1f}% | {ms:.0f} |"
        )
    base = {n: min(table["sample bs3"][n][0], table["sample bs5"][n][0]) for n in DEV_SCENES}
    print("\nRatio to the better of the two sample settings, per scene:\n")
    for m in ("fast", "balanced", "quality"):
        ratios = [table[m][n][0] / base[n] for n in DEV_SCENES]
        mean_ratio = statistics.mean(table[m][n][0] for n in DEV_SCENES) / statistics.mean(
            base.values()
        )
        print(
            f"- {m}: "
            + ", ".join(f"{n} {r:.2f}x" for n, r in zip(DEV_SCENES, ratios, strict=True))
            + f"; worst {max(ratios):.2f}x; mean bad-2 ratio {mean_ratio:.2f}x"
        )
    print(
        "\nMeasured (unfilled) pixels, mean over scenes: share of non-occluded, bad-2 among them\n"
    )
    for m, v in measured.items():
        share = statistics.mean(a for a, _ in v)
        bad = statistics.mean(b for _, b in v)
        print(f"- {m}: measured {100 * share:.1f}%, bad-2 among measured {100 * bad:.2f}%")
    print("\n## Motorcycle depth with its calib.txt (pixels with |d - d_gt| <= 2, non-occluded)\n")
    for m, (med, mean, share) in moto.items():
        print(
            f"- {m}: median relative error {100 * med:.2f}%, mean {100 * mean:.2f}% "
            f"on {100 * share:.0f}% of non-occluded pixels"
        )


ABLATIONS = {
    "balanced": {},
    "no left padding": {"pad": False},
    "no LR check": {"lr_check": "none"},
    "no fill (holes stay invalid)": {"filter": "none"},
    "fill at full resolution": {"fill_scale": 1.0},
    "OpenCV WLS recipe instead of fill": {"filter": "wls"},
    "mode SGBM (5 paths)": {"mode": "sgbm"},
    "mode HH (8 paths)": {"mode": "hh"},
    "block size 5": {"block_size": 5},
    "block size 7": {"block_size": 7},
}


def ablation() -> None:
    """One change to balanced at a time: mean bad-2 and mean absolute error over the scenes."""
    from rigkit.stereo import match, resolve_conf

    scenes = [load_scene(n) for n in DEV_SCENES]
    masks = [
        s.nocc_left if s.nocc_left is not None else nonoccluded_mask(s.disp_left, s.disp_right)
        for s in scenes
    ]
    print("\n## Ablation: one change to balanced at a time (mean over the dev scenes)\n")
    print("| variant | bad-2.0 | mean abs. error (px, covered) |\n|---|---|---|")
    for label, opts in ABLATIONS.items():
        bad, mae = [], []
        for s, mask in zip(scenes, masks, strict=True):
            conf = resolve_conf("balanced", {"min_disparity": 0, "num_disparities": scene_ndisp(s)})
            d = match(s.left, s.right, {**conf, **opts}).disparity
            bad.append(bad_pixel_rate(d, s.disp_left, 2.0, mask)["bad"])
            cov = mask & np.isfinite(d) & np.isfinite(s.disp_left)
            mae.append(float(np.mean(np.abs(d - s.disp_left)[cov])))
        print(f"| {label} | {100 * statistics.mean(bad):.2f}% | {statistics.mean(mae):.2f} |")


def speed(reps: int) -> None:
    s = load_scene("motorcycle")
    size = (640, 480)
    left = cv2.resize(s.left, size, interpolation=cv2.INTER_AREA)
    right = cv2.resize(s.right, size, interpolation=cv2.INTER_AREA)
    # a non-rectified rig, so balanced really remaps: small distortion on both cameras
    K = s.rig["left"].scaled(*size).K
    cam = Camera(*size, K, [-0.02, 0.005, 0, 0, 0])
    rig = Rig({"left": cam, "right": cam}, {"right": (np.eye(3), [-0.193, 0, 0])}, "left")
    nd = 128
    opts = {"min_disparity": 0, "num_disparities": nd}
    pipe = StereoPipeline(rig, options=opts)
    fast = StereoPipeline(rig, preset="fast", options=opts, cache=pipe.cache)
    quality = StereoPipeline(rig, preset="quality", options=opts, cache=pipe.cache)
    bare5 = cv2.StereoSGBM_create(
        0, nd, 5, 8 * 3 * 25, 32 * 3 * 25, mode=cv2.StereoSGBM_MODE_SGBM_3WAY
    )
    bare3 = cv2.StereoSGBM_create(
        0, nd, 3, 8 * 3 * 9, 32 * 3 * 9, mode=cv2.StereoSGBM_MODE_SGBM_3WAY
    )
    fns = {
        "bare SGBM_3WAY bs5": lambda: bare5.compute(left, right),
        "bare SGBM_3WAY bs3": lambda: bare3.compute(left, right),
        "balanced (rectify + disparity + filter)": lambda: pipe.process(left, right),
        "fast (whole pipeline)": lambda: fast.process(left, right),
        "quality (whole pipeline)": lambda: quality.process(left, right),
    }
    for fn in fns.values():
        fn()
    ts = {k: [] for k in fns}
    stages = []
    for _ in range(reps):  # interleaved: each round times every method once
        for k, fn in fns.items():
            t = time.perf_counter()
            out = fn()
            ts[k].append(time.perf_counter() - t)
            if k.startswith("balanced"):
                stages.append(out.info)
    med = {k: statistics.median(v) for k, v in ts.items()}
    print(f"\n## Speed at 640x480, 128 disparities, {cv2.getNumThreads()} threads, {reps} rounds\n")
    for k, v in med.items():
        print(f"- {k}: {1000 * v:.1f} ms")
    low = {k: min(v) for k, v in ts.items()}  # the least disturbed run of each (timeit's rule)
    key = "balanced (rectify + disparity + filter)"
    for ref in ("bare SGBM_3WAY bs5", "bare SGBM_3WAY bs3"):
        print(
            f"- ratio balanced / {ref[-3:]}: {med[key] / med[ref]:.2f}x of medians, "
            f"{low[key] / low[ref]:.2f}x of minima"
        )
    for key in ("rectify", "match", "filter"):
        ms = 1000 * statistics.median(i["timings"][key] for i in stages)
        print(f"  - balanced {key}: {ms:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--reps", type=int, default=3, help="timed runs per scene and method")
    ap.add_argument("--speed-reps", type=int, default=15, help="interleaved rounds at 640x480")
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--ablation", action="store_true", help="also run one change at a time")
    a = ap.parse_args()
    if not a.skip_accuracy:
        accuracy(a.reps)
    if a.ablation:
        ablation()
    speed(a.speed_reps)


if __name__ == "__main__":
    main()
