"""Hole filling after ``reproject``: rigkit's ``--fill`` against OpenCV baselines, in one run.

Input: the six Middlebury dev scenes as mono + RealSense frames (``rigkit.compare.realsense_view``:
the left view at full size is the mono camera, the right view's colour at half size and its
depth through ``rigkit.synthetic.degrade_depth`` the RealSense), reprojected with the true rig
(``reproject``, no fill). Every filler then gets the same depth, support codes and mono image
and may fill only the UNKNOWN and OCCLUDED pixels (never OUTSIDE ones), as ``--fill`` does.

Variants (``--variants``): ``degraded`` (the frame as is); the mono image made hard for a guide:
``contrast`` (contrast cut to a quarter), ``blur`` (Gaussian blur, sigma 4 px), ``plain`` (large
patches set to their mean colour, 40 % of the image); hole-heavy depth: ``holes50`` and
``holes75`` (``degrade_depth`` with random blobs over 50 % / 75 % of the RealSense image and
5 px edge holes instead of 3).

Fillers: ``rigkit`` (``rigkit.densify.fill_holes``, what ``--fill`` runs), ``gf-nc r=4/8/16``
(``guidedFilter(grey, depth*known, r, eps=1e-3*255^2) / guidedFilter(grey, known, ...)``,
measured pixels kept), ``jbf-nc`` (``cv2.ximgproc.jointBilateralFilter`` the same way),
``dt-nc`` (``cv2.ximgproc.dtFilter``, recursive mode, the same way) and ``nearest-bg`` (each
hole pixel takes the farther of the nearest known depths on either side of it along the
baseline, ``rigkit.fit.feature_fill.background_fill``). ``cv2.ximgproc.fastBilateralSolverFilter``
is not a baseline: the pip build raises "needs to be compiled with EIGEN" (checked at start).

Metrics (``rigkit.evaluate.depth_metrics``): good = share of all ground-truth pixels within 5 %
(missing counts as not good); AbsRel over covered pixels; "holes good" = the same good rate over
the hole pixels only (ground truth known, no depth after reprojection, code UNKNOWN or
OCCLUDED); "holes AbsRel" = AbsRel over the hole pixels that got filled; "holes cover"; ms =
median fill time over the frames. Timing (``--timing``): the demo frame (motorcycle, 741x497) and
the same frame at 4K (3840 wide), fillers interleaved call by call, medians of ``--runs``, with
OpenCV on all threads and on one.

usage: .venv/bin/python benchmarks/fill.py [--scenes cones,teddy] [--variants degraded,holes50]
           [--methods rigkit,gf-nc r=8] [--timing] [--runs 15] [--per-scene] [--set jump=0.05]
       .venv/bin/python benchmarks/fill.py --feature   (the feature method's hole fill)
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import fill_membrane
import numpy as np

from rigkit.compare import realsense_view
from rigkit.datasets import DEV_SCENES, bundled_scene, load_scene
from rigkit.densify import fill_holes
from rigkit.evaluate import depth_metrics
from rigkit.fit import FITTERS
from rigkit.fit.base import Support
from rigkit.fit.feature_fill import background_fill
from rigkit.rig import Rig
from rigkit.synthetic import degrade_depth

VARIANTS = ("degraded", "contrast", "blur", "plain", "holes50", "holes75")
FILL_CODES = (int(Support.UNKNOWN), int(Support.OCCLUDED))
EPS = 1e-3 * 255**2  # the guided-filter regularisation (grey levels squared)


# ---------------------------------------------------------------- inputs
def frame(scene, variant: str, seed: int = 0) -> dict:
    """The reprojected frame of one scene and variant: mono BGR, depth (NaN holes), support,
    ground truth, and whether the baseline runs along x."""
    f = realsense_view(scene, scale=0.5, degrade=variant not in ("holes50", "holes75"), seed=seed)
    rs_depth = f.rs_depth
    if variant in ("holes50", "holes75"):
        clean = realsense_view(scene, scale=0.5, degrade=False).rs_depth
        frac = 0.5 if variant == "holes50" else 0.75
        rs_depth = degrade_depth(clean, seed=seed, edge_px=5, blob_fraction=frac)
    mono = hard_guide(f.mono, variant, seed)
    res = FITTERS["reproject"]().fit(mono, f.rs_color, rs_depth, f.rig)
    t = f.rig.transform("realsense", "mono")[:3, 3]
    return {
        "mono": mono,
        "depth": res.depth,
        "support": res.support,
        "gt": f.gt,
        "along_x": bool(abs(t[0]) >= abs(t[1])),
    }


def hard_guide(mono: np.ndarray, variant: str, seed: int = 0) -> np.ndarray:
    """The mono image made a poor guide: contrast / blur / plain, else unchanged."""
    if variant == "contrast":
        return np.clip(128 + (mono.astype(np.float32) - 128) / 4, 0, 255).astype(np.uint8)
    if variant == "blur":
        return cv2.GaussianBlur(mono, (0, 0), 4.0)
    if variant == "plain":
        out = mono.copy()
        h, w = mono.shape[:2]
        rng = np.random.default_rng(seed)
        done = np.zeros((h, w), bool)
        while done.mean() < 0.4:
            pw, ph = int(rng.integers(w // 8, w // 3)), int(rng.integers(h // 8, h // 3))
            x, y = int(rng.integers(0, w - pw)), int(rng.integers(0, h - ph))
            patch = out[y : y + ph, x : x + pw]
            patch[:] = patch.reshape(-1, 3).mean(axis=0).astype(np.uint8)
            done[y : y + ph, x : x + pw] = True
        return out
    return mono


def scaled_frame(f: dict, width: int) -> dict:
    """The demo frame at another mono width (4K): the mono image enlarged, the RealSense depth
    reprojected into the enlarged mono camera."""
    scene = bundled_scene()
    v = realsense_view(scene, scale=0.5, degrade=True, seed=0)
    h = round(v.mono.shape[0] * width / v.mono.shape[1])
    mono_cam = v.rig["mono"].scaled(width, h)
    T = v.rig.transform("mono", "realsense")
    rig = Rig(
        {"mono": mono_cam, "realsense": v.rig["realsense"]},
        {"realsense": (T[:3, :3], T[:3, 3])},
        reference="mono",
    )
    mono = cv2.resize(v.mono, (width, h), interpolation=cv2.INTER_CUBIC)
    res = FITTERS["reproject"]().fit(mono, v.rs_color, v.rs_depth, rig)
    return {"mono": mono, "depth": res.depth, "support": res.support, "along_x": f["along_x"]}


# ---------------------------------------------------------------- fillers
def _grey(mono):
    return cv2.cvtColor(mono, cv2.COLOR_BGR2GRAY) if mono.ndim == 3 else mono


def _wanted(depth, support):
    lut = np.zeros(256, np.uint8)
    lut[list(FILL_CODES)] = 1
    return ~(depth > 0) & cv2.LUT(support, lut).view(bool)


def _normalized(depth, support, smooth) -> np.ndarray:
    """Normalized convolution: smooth(depth * known) / smooth(known) on the wanted pixels."""
    known = np.isfinite(depth)
    k = known.astype(np.float32)
    num = smooth(np.where(known, depth, 0).astype(np.float32))
    den = smooth(k)
    with np.errstate(divide="ignore", invalid="ignore"):
        est = num / den
    take = _wanted(depth, support) & (den > 1e-3) & (est > 0)
    out = depth.copy()
    out[take] = est[take]
    return out


def gf_nc(r: int):
    def run(depth, mono, support, along_x):
        g = _grey(mono)
        return _normalized(depth, support, lambda a: cv2.ximgproc.guidedFilter(g, a, r, EPS))

    return run


def jbf_nc(depth, mono, support, along_x):
    g = _grey(mono).astype(np.float32)
    return _normalized(
        depth, support, lambda a: cv2.ximgproc.jointBilateralFilter(g, a, 17, 16.0, 8.0)
    )


def dt_nc(depth, mono, support, along_x):
    g = _grey(mono)
    return _normalized(
        depth,
        support,
        lambda a: cv2.ximgproc.dtFilter(g, a, 16.0, 16.0, mode=cv2.ximgproc.DTF_RF),
    )


def nearest_bg(depth, mono, support, along_x):
    nan = np.full(depth.shape, np.nan, np.float32)
    est = background_fill(depth, nan, along_x, 0.1)
    take = _wanted(depth, support) & np.isfinite(est)
    out = depth.copy()
    out[take] = est[take]
    return out


FILL_OPTIONS: dict = {}  # --set: options for rigkit's fill_holes


def rigkit_fill(depth, mono, support, along_x):
    return fill_holes(depth, mono, support, **FILL_OPTIONS)[0]


def membrane_fill(depth, mono, support, along_x):
    return fill_membrane.fill_holes(depth, mono, support)[0]


METHODS = {
    "rigkit": rigkit_fill,
    "membrane": membrane_fill,
    "gf-nc r=4": gf_nc(4),
    "gf-nc r=8": gf_nc(8),
    "gf-nc r=16": gf_nc(16),
    "jbf-nc": jbf_nc,
    "dt-nc": dt_nc,
    "nearest-bg": nearest_bg,
}


# ---------------------------------------------------------------- runs
def score(out, f) -> dict:
    holes = _wanted(f["depth"], f["support"]) & np.isfinite(f["gt"])
    m = depth_metrics(out, f["gt"])
    mh = depth_metrics(out, f["gt"], mask=holes)
    return {
        "good": m["good_rate"],
        "abs_rel": m["abs_rel"],
        "hole_good": mh["good_rate"],
        "hole_abs_rel": mh["abs_rel"],
        "hole_cover": mh["coverage"],
        "hole_share": mh["n"] / m["n"],
    }


def evaluate(scenes, variants, methods, repeat: int = 3) -> list[dict]:
    rows = []
    for name in scenes:
        scene = load_scene(name)
        for var in variants:
            f = frame(scene, var)
            for label in methods:
                fn = METHODS[label]
                times = []
                for _ in range(repeat):
                    t0 = time.perf_counter()
                    out = fn(f["depth"], f["mono"], f["support"], f["along_x"])
                    times.append(time.perf_counter() - t0)
                rows.append(
                    {"scene": name, "variant": var, "method": label, **score(out, f)}
                    | {"ms": 1000 * statistics.median(times)}
                )
            print(f"# {name} / {var} done", flush=True)
    return rows


def print_summary(rows, per_scene: bool) -> None:
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    keys = ("good", "abs_rel", "hole_good", "hole_abs_rel", "hole_cover", "ms")
    for var in variants:
        sub = [r for r in rows if r["variant"] == var]
        share = np.mean([r["hole_share"] for r in sub])
        print(f"\n### {var} (means over {len({r['scene'] for r in sub})} scenes; holes are")
        print(f"{100 * share:.1f} % of the ground-truth pixels)\n")
        print("| method | good | AbsRel | holes good | holes AbsRel | holes cover | ms |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
        for meth in methods:
            v = {k: np.mean([r[k] for r in sub if r["method"] == meth]) for k in keys}
            v["ms"] = statistics.median([r["ms"] for r in sub if r["method"] == meth])
            print(
                f"| {meth} | {v['good']:.3f} | {v['abs_rel']:.4f} | {v['hole_good']:.3f} | "
                f"{v['hole_abs_rel']:.4f} | {v['hole_cover']:.3f} | {v['ms']:.1f} |"
            )
        if per_scene:
            scenes = list(dict.fromkeys(r["scene"] for r in sub))
            print("\ngood per scene:\n")
            print("| method | " + " | ".join(scenes) + " |")
            print("| --- |" + " ---: |" * len(scenes))
            for meth in methods:
                vals = [
                    next(r["good"] for r in sub if r["method"] == meth and r["scene"] == s)
                    for s in scenes
                ]
                print(f"| {meth} | " + " | ".join(f"{x:.3f}" for x in vals) + " |")


def timing(methods, runs: int) -> None:
    """Median ms of each filler on the demo frame and at 4K, interleaved call by call: wall
    clock and process CPU time (the steadier figure on a shared machine)."""
    demo = frame(bundled_scene(), "degraded")
    frames = {"demo 741x497": demo, "4K 3840x2575": scaled_frame(demo, 3840)}
    threads = cv2.getNumThreads()
    print("\n| frame | cv2 threads | method | ms | x gf-nc r=8 | CPU ms | CPU x gf-nc r=8 |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: |")
    for fname, f in frames.items():
        for nt in (threads, 1):
            cv2.setNumThreads(nt)
            wall = {m: [] for m in methods}
            cpu = {m: [] for m in methods}
            rng = np.random.default_rng(0)
            for i in range(runs + 1):
                for m in rng.permutation(list(methods)):
                    t0, c0 = time.perf_counter(), time.process_time()
                    METHODS[m](f["depth"], f["mono"], f["support"], f["along_x"])
                    if i:  # the first round warms up
                        wall[m].append(time.perf_counter() - t0)
                        cpu[m].append(time.process_time() - c0)
            med = {m: 1000 * statistics.median(v) for m, v in wall.items()}
            cmed = {m: 1000 * statistics.median(v) for m, v in cpu.items()}
            ref, cref = med.get("gf-nc r=8"), cmed.get("gf-nc r=8")
            for m in methods:
                ratio = f"{med[m] / ref:.2f}" if ref else ""
                cratio = f"{cmed[m] / cref:.2f}" if cref else ""
                print(
                    f"| {fname} | {nt} | {m} | {med[m]:.1f} | {ratio} | {cmed[m]:.1f} | {cratio} |",
                    flush=True,
                )
    cv2.setNumThreads(threads)


def feature_hole_fill(scenes, radius: int = 4) -> None:
    """The feature method (``robust``) with its hole fill as it is (the farther of the nearest
    depths along the baseline, ``feature_fill.background_fill``) and with this module's
    far-side normalized convolution in its place (a box filter: the function gets no guide),
    on benchmarks/transfer_middlebury.py's frames."""
    import transfer_middlebury as tm

    from rigkit import densify
    from rigkit.fit import feature

    def far_side_fill(dense, fallback, along_x, max_gap):
        d = dense if along_x else dense.T
        z = np.ascontiguousarray(np.where(np.isfinite(d), d, 0), np.float32)
        idx = np.flatnonzero(z.ravel() == 0)
        est = densify._fill_level(z, None, idx, radius, 0.0, 0.1, 3)
        out = np.where(np.isfinite(d), d, fallback if along_x else fallback.T)
        out.ravel()[idx[est > 0]] = est[est > 0]
        out = out.astype(np.float32)
        return out if along_x else np.ascontiguousarray(out.T)

    kept = feature.background_fill
    print("\n| feature robust hole fill | condition | mean good | " + " | ".join(scenes) + " |")
    print("| --- | --- | ---: |" + " ---: |" * len(scenes))
    variants = (("background_fill (as is)", kept), (f"far-side NC, r={radius}", far_side_fill))
    for label, fn in variants:
        feature.background_fill = fn
        try:
            rows = tm.evaluate([("feature", "robust")], scenes)
        finally:
            feature.background_fill = kept
        for cond in tm.CONDITIONS:
            g = [r["good_rate"] for r in rows if r["condition"] == cond]
            cells = " | ".join(f"{x:.3f}" for x in g)
            print(f"| {label} | {cond} | {np.mean(g):.3f} | {cells} |", flush=True)


def check_fbs() -> str:
    g = np.zeros((8, 8), np.uint8)
    z = np.zeros((8, 8), np.float32)
    try:
        cv2.ximgproc.fastBilateralSolverFilter(g, z, z + 1)
    except cv2.error as exc:
        return "absent: " + str(exc).strip().splitlines()[-1].split(") ", 1)[-1]
    return "present"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenes", default=",".join(DEV_SCENES))
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--timing", action="store_true", help="time the demo frame and 4K instead")
    p.add_argument("--runs", type=int, default=15, help="timing rounds (default 15)")
    p.add_argument("--per-scene", action="store_true", help="also print good per scene")
    p.add_argument(
        "--feature",
        action="store_true",
        help="the feature method's hole fill as it is and with the far-side fill instead",
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="rigkit fill_holes option"
    )
    a = p.parse_args(argv)
    FILL_OPTIONS.update({k: float(v) for k, v in (x.split("=", 1) for x in a.set)})
    if "radius" in FILL_OPTIONS:
        FILL_OPTIONS["radius"] = int(FILL_OPTIONS["radius"])
    methods = a.methods.split(",")
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        p.error(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    print(f"# cv2 {cv2.__version__}; fastBilateralSolverFilter: {check_fbs()}")
    if a.timing:
        timing(methods, a.runs)
        return 0
    if a.feature:
        feature_hole_fill(a.scenes.split(","))
        return 0
    rows = evaluate(a.scenes.split(","), a.variants.split(","), methods)
    print_summary(rows, a.per_scene)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
