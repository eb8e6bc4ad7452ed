"""Compare every rigkit method on the real dev scenes and write docs/comparison.md.

usage: .venv/bin/python examples/compare_methods.py [--data ../shared/data] [--out docs]

For each Middlebury dev scene the left view plays the mono camera and the right view plays the
RealSense (colour at half size, depth from its ground truth: clean, and through the
RealSense-like degradation). It writes a figure per scene to docs/img/, tables of the metrics,
and how each method degrades as the rig gets worse (calibration error, resolution ratio,
baseline), then docs/comparison.md. Every number in that page comes from this one run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from rigkit import io, viz
from rigkit import synthetic as syn
from rigkit.compare import METHODS, RigFrame, realsense_view, run_fitters, stereo_depth
from rigkit.datasets import DEV_SCENES, find_data_root, load_scene
from rigkit.evaluate import depth_metrics
from rigkit.rig import Rig

LABELS = [*METHODS, "stereo"]
ROT_ERRORS = (0.0, 0.5, 1.0, 2.0)  # degrees
RS_SCALES = (0.5, 0.25, 0.125)  # RealSense colour size relative to the mono image
MONO_RATIOS = (1, 2, 4)  # synthetic mono size over a 640x480 RealSense
BASELINES = (0.025, 0.05, 0.1, 0.2)  # metres (synthetic rig)


def score(frame: RigFrame, results: dict) -> dict:
    return {
        k: dict(depth_metrics(r["depth"], frame.gt, frame.mask), seconds=r["seconds"])
        for k, r in results.items()
    }


def run_scene(scene, degrade: bool) -> tuple[RigFrame, dict]:
    frame = realsense_view(scene, degrade=degrade, seed=0)
    results = run_fitters(frame)
    depth, secs = stereo_depth(scene)
    results["stereo"] = {"depth": depth, "seconds": secs}
    return frame, results


def scene_figure(frame: RigFrame, results: dict, path: Path) -> None:
    known = frame.gt[np.isfinite(frame.gt)]
    near, far = (float(v) for v in np.percentile(known, [1, 99]))
    col = lambda d: viz.colorize_depth(d, near, far)  # noqa: E731
    top = [
        ("mono", frame.mono),
        ("RealSense depth", col(frame.rs_depth)),
        ("ground truth", col(frame.gt)),
    ]
    top += [(k, col(results[k]["depth"])) for k in LABELS]
    bottom = [("", np.full_like(frame.mono, 255))] * 3
    bottom += [(f"{k} error", viz.error_map(results[k]["depth"], frame.gt)) for k in LABELS]
    grid = viz.figure_grid([top, bottom], tile_height=110)
    keys = [lambda w: viz.depth_colorbar(near, far, w), viz.error_colorbar]
    io.write_image(path, viz.with_key(grid, keys))


def rotated(rig: Rig, degrees: float) -> Rig:
    """The rig with an error of ``degrees`` added to the RealSense rotation (axis (1, 1, 0))."""
    import cv2

    axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    dR, _ = cv2.Rodrigues(axis * np.deg2rad(degrees))
    R, t = rig.poses["realsense"]
    return Rig(dict(rig.cameras), {"realsense": (dR @ R, t)}, reference="mono")


def calibration_sweep(scenes) -> dict:
    """Mean good rate of reproject (degraded input) for each rotation error."""
    out = {}
    for deg in ROT_ERRORS:
        rates = []
        for s in scenes:
            f = realsense_view(s, degrade=True, seed=0)
            f.rig = rotated(f.rig, deg)
            r = run_fitters(f, {"reproject": METHODS["reproject"]})
            rates.append(depth_metrics(r["reproject"]["depth"], f.gt, f.mask)["good_rate"])
        out[deg] = float(np.mean(rates))
    return out


def resolution_sweep(scenes) -> dict:
    """Mean good rate per method for each RealSense scale (degraded input)."""
    out = {}
    for scale in RS_SCALES:
        acc = {k: [] for k in METHODS}
        for s in scenes:
            f = realsense_view(s, scale=scale, degrade=True, seed=0)
            for k, m in score(f, run_fitters(f)).items():
                acc[k].append(m["good_rate"])
        out[scale] = {k: float(np.mean(v)) for k, v in acc.items()}
    return out


def synthetic_frame(scene, mono_size, rs_size, baseline, angle_deg=1.0, supersample=2):
    rig = syn.example_rig(
        mono_size=mono_size, rs_size=rs_size, baseline=baseline, angle_deg=angle_deg
    )
    mono, gt = syn.render(scene, rig["mono"], supersample=supersample)
    T = rig.pose("realsense")
    rs_color, rs_depth = syn.render(scene, rig["realsense"], T[:3, :3], T[:3, 3], supersample=2)
    return RigFrame(
        "synthetic", mono, rs_color, syn.degrade_depth(rs_depth, seed=0), gt, np.isfinite(gt), rig
    )


def ratio_sweep() -> dict:
    """Good rate per method on the synthetic room for each mono / RealSense size ratio."""
    scene = syn.default_scene(seed=4)
    out = {}
    for r in MONO_RATIOS:
        f = synthetic_frame(
            scene, (640 * r, 480 * r), (640, 480), 0.05, supersample=2 if r < 4 else 1
        )
        out[r] = {k: m["good_rate"] for k, m in score(f, run_fitters(f)).items()}
    return out


def baseline_sweep() -> dict:
    """Good rate per method on the synthetic room for each baseline (degraded depth)."""
    scene = syn.default_scene(seed=3)
    out = {}
    for b in BASELINES:
        rig = syn.example_rig(mono_size=(960, 720), rs_size=(480, 360), baseline=b, angle_deg=1.0)
        mono, gt = syn.render(scene, rig["mono"], supersample=2)
        T = rig.pose("realsense")
        rs_color, rs_depth = syn.render(scene, rig["realsense"], T[:3, :3], T[:3, 3], supersample=2)
        f = RigFrame(
            "synthetic",
            mono,
            rs_color,
            syn.degrade_depth(rs_depth, seed=0),
            gt,
            np.isfinite(gt),
            rig,
        )
        out[b] = {k: m["good_rate"] for k, m in score(f, run_fitters(f)).items()}
    return out


def table(rows, header) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def pct(x: float) -> str:
    return "–" if not np.isfinite(x) else f"{100 * x:.1f}%"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="the shared data folder")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    args = ap.parse_args(argv)
    root = args.data or find_data_root()
    if root is None:
        print("the shared data folder was not found; pass --data", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    scenes = [load_scene(n, root) for n in DEV_SCENES]
    (args.out / "img").mkdir(parents=True, exist_ok=True)
    metrics = {}  # (scene, condition) -> label -> metrics
    for s in scenes:
        for cond in ("clean", "degraded"):
            frame, results = run_scene(s, degrade=cond == "degraded")
            metrics[s.name, cond] = score(frame, results)
            if cond == "degraded":
                scene_figure(frame, results, args.out / "img" / f"compare_{s.name}.png")
        print(f"{s.name}: done", file=sys.stderr)
    calib = calibration_sweep(scenes)
    res = resolution_sweep(scenes)
    base = baseline_sweep()
    ratio = ratio_sweep()
    page = render_page(metrics, calib, res, ratio, base, time.perf_counter() - t0)
    io.atomic_write_text(args.out / "comparison.md", page)
    print(f"wrote {args.out / 'comparison.md'} in {time.perf_counter() - t0:.0f} s")
    return 0


def render_page(metrics, calib, res, ratio, base, seconds) -> str:
    mean = {
        (cond, k): float(np.mean([metrics[s, cond][k]["good_rate"] for s in DEV_SCENES]))
        for cond in ("clean", "degraded")
        for k in LABELS
    }
    parts = [PAGE_HEAD]
    for cond in ("clean", "degraded"):
        rows = []
        for s in DEV_SCENES:
            for k in LABELS:
                m = metrics[s, cond][k]
                rows.append(
                    [
                        s,
                        k,
                        pct(m["coverage"]),
                        f"{m['abs_rel']:.4f}",
                        pct(m["good_rate"]),
                        f"{m['seconds'] * 1000:.0f}",
                    ]
                )
        parts.append(
            f"\n### {cond.capitalize()} RealSense depth\n\n"
            + table(rows, ["scene", "method", "coverage", "AbsRel", "good (<5%)", "ms"])
        )
        parts.append(
            "\nMean good rate over the six scenes: "
            + ", ".join(f"{k} **{pct(mean[cond, k])}**" for k in LABELS)
            + ".\n"
        )
    parts.append(
        "\n## Pictures (degraded RealSense depth)\n\nTop: mono image, RealSense depth, "
        "ground truth, then each method. Bottom: relative error of each method (black 0, "
        "bright 10% or more, blue: no depth, grey: no ground truth).\n"
    )
    for s in DEV_SCENES:
        parts.append(f"\n**{s}**\n\n![{s}](img/compare_{s}.png)\n")
    parts.append(
        "\n## When the rig gets worse\n\n### Calibration error (reproject)\n\n"
        "An error added to the RealSense rotation in the rig file (axis (1, 1, 0)); mean "
        "good rate over the six scenes, degraded depth. The feature methods use no "
        f"calibration: feature-robust stays at {pct(mean['degraded', 'feature-robust'])}.\n\n"
    )
    parts.append(
        table(
            [[f"{d}°", pct(v)] for d, v in calib.items()], ["rotation error", "reproject good rate"]
        )
    )
    parts.append(
        "\n\n### Resolution ratio\n\nA 640x480 RealSense beside a mono camera 1, 2 and 4 "
        "times its size (synthetic room, 50 mm baseline, 1° of rotation, degraded depth; good "
        "rate). A D415 beside a 4384x3288 camera is a ratio of 6.9.\n\n"
    )
    parts.append(
        table(
            [
                [f"{r}x ({640 * r}x{480 * r})", *(pct(v[k]) for k in METHODS)]
                for r, v in ratio.items()
            ],
            ["mono / RealSense", *METHODS],
        )
    )
    parts.append(
        "\n\nThe same on the Middlebury scenes, shrinking the RealSense colour to 1/2, 1/4 and "
        "1/8 of the mono image (mean good rate, degraded depth). Here the RealSense image itself "
        "becomes tiny (1/8 of a 450-pixel view is 56 pixels wide), and that, more than the "
        "ratio, is what breaks feature matching.\n\n"
    )
    parts.append(
        table(
            [[f"1/{round(1 / sc)}", *(pct(v[k]) for k in METHODS)] for sc, v in res.items()],
            ["RealSense size", *METHODS],
        )
    )
    parts.append(
        "\n\n### Baseline\n\nA synthetic room (`rigkit.synthetic.default_scene`, "
        "0.75–4 m), mono 960x720, RealSense 480x360, 1° of rotation, degraded depth.\n\n"
    )
    parts.append(
        table(
            [[f"{b * 1000:.0f} mm", *(pct(v[k]) for k in METHODS)] for b, v in base.items()],
            ["baseline", *METHODS],
        )
    )
    parts.append("\n\n" + advice(mean, calib, res, base))
    parts.append(
        f"\n\n---\nRegenerate with `.venv/bin/python examples/compare_methods.py` "
        f"({seconds:.0f} s on 2 cores).\n"
    )
    return "".join(parts)


def advice(mean, calib, res, base) -> str:
    rob, rep, pap, fil = (
        mean["degraded", k]
        for k in ("feature-robust", "reproject", "feature-paper", "reproject-fill")
    )
    worst = max(calib)
    return (
        "## Which method to choose\n\n"
        f"- **Calibrated and the calibration holds: `reproject`.** It is the only method that "
        f"measures every pixel it outputs: on the pixels it covers its median error is the "
        f"RealSense's own. It leaves the pixels the RealSense cannot see empty (good rate "
        f"{pct(rep)} with degraded depth); `--fill` completes them from the mono image "
        f"({pct(fil)}). A "
        f"rotation error of {worst}° drops its good rate to {pct(calib[worst])}: recalibrate "
        f"after any knock to the mount.\n"
        f"- **No calibration, or a rig that moves: `feature --preset robust`** "
        f"(good rate {pct(rob)}, against {pct(pap)} for the paper's method). It needs texture "
        f"in both images and says so when matching fails.\n"
        f"- **No board, but a calibrated route: `auto`** (good rate {pct(mean['degraded', 'auto'])}"
        f" with degraded depth, given only the RealSense intrinsics). It self-calibrates the rig "
        f"from the frames (`rigkit selfcal`; here from one frame each) and reprojects with it, "
        f"then fills holes as `--fill` does; with more frames, calibrate once and reuse the rig "
        f"file. It refuses frames that cannot determine the rig (docs/selfcal.md).\n"
        f"- **`feature --preset paper`** only to reproduce the paper: superpixel means give "
        f"blocky depth and leave superpixels without matches empty.\n"
        f"- **Stereo** needs two cameras of similar resolution and a calibration; it is shown "
        f"here on the full-size Middlebury pair as a reference (good rate "
        f"{pct(mean['degraded', 'stereo'])}), not on the half-size RealSense colour.\n"
    )


PAGE_HEAD = """# Which method? rigkit's methods compared on real data

Every figure and number on this page comes from `.venv/bin/python examples/compare_methods.py`,
run on the six Middlebury dev scenes in `../shared/data` (cones, teddy, art, books, moebius,
motorcycle).

**Set-up.** The left view plays the mono camera at full size. The right view plays a RealSense
beside it: its colour downsampled to half size, and its depth taken from the right view's ground
truth, once **clean** and once **degraded** like a RealSense (`rigkit.synthetic.degrade_depth`:
noise growing as z², 1 mm steps, holes beside occluding edges and in random blobs). Each method
fits a depth map for the mono camera; it is scored against the left view's ground truth on every
pixel that has one, occluded pixels included.

- **coverage**: the share of ground-truth pixels that got a depth;
- **AbsRel**: the mean of |Δz|/z over covered pixels;
- **good**: the share of ground-truth pixels within 5% of the truth (missing counts as not good).

Methods: `reproject` (calibrated; the Middlebury rig's real geometry), `feature-paper` (the paper's
method as published), `feature-robust` (rigkit's improved calibration-free method), `auto`
(`rigkit fit --method auto`: the rig self-calibrated from this one frame, given only the RealSense
intrinsics, then reproject with hole filling; its time includes the self-calibration) and
`stereo` (`rigkit stereo`, balanced preset, on the full-size pair: a reference, not a RealSense
set-up).

## Metrics
"""


if __name__ == "__main__":
    sys.exit(main())
