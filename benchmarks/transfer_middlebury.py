"""Depth transfer between the two views of the Middlebury dev scenes: the real benchmark of the
``feature`` (and ``reproject``) methods.

The right view plays the RealSense: its colour at half size, its depth from its ground truth at
half size (nearest pixel), once clean and once through ``rigkit.synthetic.degrade_depth``. The
left view plays the mono camera at full size; its ground-truth depth is the reference. For each
method / preset and scene it prints coverage (share of ground-truth pixels that got a depth),
AbsRel (over covered pixels) and good rate (share of ground-truth pixels within 5%; missing
counts as not good), from ``rigkit.evaluate.depth_metrics``.

Low-texture variants (``--textures``) change both colour images the same way, leaving the depth
alone: ``contrast`` cuts the contrast to a quarter around the mean, ``blur`` is a strong Gaussian
blur (sigma 1% of the image width), ``patches`` pastes three large plain rectangles (each about
an eighth of the image, in its mean colour) at the same places in both views.

Outlier conditions (``--outliers``: clean and both, for paper / robust / auto, with the ratio to
clean) start from the clean depth and replace 2% of its known pixels, chosen at random (seed
0), by uniform random depths (``rigkit.synthetic.add_outliers``): ``outliers2pct_in_range``
0.3-10 m, inside a D4xx's range (flying pixels at edges); ``outliers2pct_far`` 20-80 m.

usage: .venv/bin/python benchmarks/transfer_middlebury.py [--scenes cones,teddy]
           [--methods feature:paper,feature:robust,reproject] [--set KEY=VALUE ...] [--json out]
           [--textures original,contrast,blur,patches] [--conditions clean,degraded,...]
       .venv/bin/python benchmarks/transfer_middlebury.py --ablation   (docs/feature.md table)
       .venv/bin/python benchmarks/transfer_middlebury.py --outliers   (docs/feature.md table)
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import cv2
import numpy as np

from rigkit.compare import realsense_view
from rigkit.datasets import DEV_SCENES, load_scene
from rigkit.evaluate import depth_metrics
from rigkit.fit import FITTERS
from rigkit.io.realsense_frames import MAX_DEPTH_M, limit_depth
from rigkit.synthetic import add_outliers

CONDITIONS = ("clean", "degraded")
# share of the known depth pixels replaced, and the range (m) their random depths come from
OUTLIERS = {"outliers2pct_in_range": (0.02, 0.3, 10.0), "outliers2pct_far": (0.02, 20.0, 80.0)}
ALL_CONDITIONS = CONDITIONS + tuple(OUTLIERS)
DEFAULT_METHODS = "feature:paper,feature:robust,reproject"
TEXTURES = ("original", "contrast", "blur", "patches")


def low_texture(img: np.ndarray, kind: str, seed: int = 0) -> np.ndarray:
    """A low-texture version of an H x W x 3 uint8 image (see the module docstring); the same
    ``kind`` and ``seed`` give the same change at the same relative places in any image size."""
    if kind == "original":
        return img
    f = img.astype(np.float32)
    if kind == "contrast":
        mean = f.reshape(-1, 3).mean(0)
        return np.clip(np.round(mean + (f - mean) / 4), 0, 255).astype(np.uint8)
    if kind == "blur":
        return cv2.GaussianBlur(img, (0, 0), 0.01 * img.shape[1])
    if kind == "patches":
        h, w = img.shape[:2]
        out = img.copy()
        rng = np.random.default_rng(seed)
        for _ in range(3):  # each about 1/8 of the image: (0.35 w) x (0.35 h)
            x0, y0 = rng.uniform(0, 0.65, 2)
            xs = slice(round(x0 * w), round((x0 + 0.35) * w))
            ys = slice(round(y0 * h), round((y0 + 0.35) * h))
            out[ys, xs] = np.round(f[ys, xs].reshape(-1, 3).mean(0)).astype(np.uint8)
        return out
    raise ValueError(f"unknown texture variant {kind!r}; choose {', '.join(TEXTURES)}")


def realsense_inputs(
    scene, condition="clean", seed=0, texture="original", max_depth: float | None = MAX_DEPTH_M
):
    """(mono BGR full size, RealSense colour half size, RealSense depth half size, rig with
    cameras mono + realsense) for one scene; ``condition`` one of ALL_CONDITIONS, ``texture``
    one of TEXTURES. The frame is ``rigkit.compare.realsense_view``, as in the demo and
    docs/comparison.md. Depth beyond ``max_depth`` (m; None: none) is unknown, as ``rigkit
    fit`` reads it (``limit_depth``; 20 m is its default ``--max-depth``)."""
    if condition not in ALL_CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose {', '.join(ALL_CONDITIONS)}")
    f = realsense_view(scene, scale=0.5, degrade=condition == "degraded", seed=seed)
    mono, color = low_texture(f.mono, texture), low_texture(f.rs_color, texture)
    depth = f.rs_depth
    if condition in OUTLIERS:
        depth = add_outliers(depth, *OUTLIERS[condition], seed=seed)
    return mono, color, limit_depth(depth, max_depth), f.rig


def method_specs(text: str) -> list[tuple[str, str | None]]:
    """ "feature:paper,reproject" -> [("feature", "paper"), ("reproject", None)]; reproject is
    dropped (with a note) while it is still a placeholder."""
    out = []
    for item in text.split(","):
        name, _, preset = item.partition(":")
        try:
            FITTERS[name](**({"preset": preset} if preset else {}))
        except Exception as exc:  # a placeholder raises on construction
            print(f"# skipping {item}: {exc}", file=sys.stderr)
            continue
        out.append((name, preset or None))
    return out


def evaluate(
    specs,
    scenes,
    conditions=CONDITIONS,
    extra: dict | None = None,
    textures=("original",),
    max_depth: float | None = MAX_DEPTH_M,
) -> list[dict]:
    """Run every (method, preset) on every scene, condition and texture variant, the depth read
    as ``rigkit fit --max-depth max_depth`` reads it; one dict of metrics per run (the scene
    named "scene" or "scene/variant")."""
    rows = []
    for name, tex in ((n, t) for n in scenes for t in textures):
        scene = load_scene(name)
        for cond in conditions:
            mono, color, depth, rig = realsense_inputs(scene, cond, 0, tex, max_depth)
            for method, preset in specs:
                opts = dict(extra or {}) if method == "feature" else {}
                if preset:
                    opts["preset"] = preset
                fitter = FITTERS[method](**opts)
                t0 = time.perf_counter()
                res = fitter.fit(mono, color, depth, rig)
                dt = time.perf_counter() - t0
                m = depth_metrics(res.depth, scene.depth_left)
                rows.append(
                    {
                        "scene": name if tex == "original" else f"{name}/{tex}",
                        "condition": cond,
                        "method": method + (f":{preset}" if preset else ""),
                        "coverage": m["coverage"],
                        "abs_rel": m["abs_rel"],
                        "good_rate": m["good_rate"],
                        "rmse": m["rmse"],
                        "seconds": dt,
                    }
                )
    return rows


def print_table(rows) -> None:
    print("| condition | method | scene | coverage | AbsRel | good rate |")
    print("| --- | --- | --- | ---: | ---: | ---: |")
    for r in rows:
        print(
            f"| {r['condition']} | {r['method']} | {r['scene']} | {r['coverage']:.3f} | "
            f"{r['abs_rel']:.4f} | {r['good_rate']:.3f} |"
        )
    methods = list(dict.fromkeys(r["method"] for r in rows))
    conds = list(dict.fromkeys(r["condition"] for r in rows))
    print(f"\nmean good rate ({' / '.join(conds)}):")
    for meth in methods:
        vals = [
            np.mean([r["good_rate"] for r in rows if r["method"] == meth and r["condition"] == c])
            for c in conds
        ]
        print(f"  {meth:20s} " + " / ".join(f"{v:.3f}" for v in vals))
    if len(methods) >= 2:
        base = methods[0]
        print(f"\ngood-rate ratio to {base} per scene and condition:")
        for meth in methods[1:]:
            parts = []
            for r in rows:
                if r["method"] != meth:
                    continue
                b = next(
                    x
                    for x in rows
                    if x["method"] == base
                    and x["scene"] == r["scene"]
                    and x["condition"] == r["condition"]
                )
                ratio = r["good_rate"] / b["good_rate"] if b["good_rate"] > 0 else float("inf")
                parts.append(f"{r['scene']}/{r['condition']} {ratio:.2f}")
            print(f"  {meth}: " + ", ".join(parts))
            diffs = [
                (r["good_rate"] - _base_rate(rows, base, r), f"{r['scene']}/{r['condition']}")
                for r in rows
                if r["method"] == meth
            ]
            worst = min(diffs)
            below = sum(d < 0 for d, _ in diffs)
            print(
                f"  {meth}: worse than {base} in {below} of {len(diffs)} cases; worst "
                f"{worst[0]:+.3f} good rate ({worst[1]})"
            )


def _base_rate(rows, base, r) -> float:
    return next(
        x["good_rate"]
        for x in rows
        if x["method"] == base and x["scene"] == r["scene"] and x["condition"] == r["condition"]
    )


# One change at a time: added to ``paper``, or taken back out of ``robust`` (docs/feature.md).
ABLATION = [
    ("paper", "paper", {}),
    ("paper + median", "paper", {"aggregate": "median"}),
    ("paper + plane per superpixel", "paper", {"aggregate": "plane"}),
    ("paper + reject edge/hole matches", "paper", {"edge_jump": 0.03}),
    ("paper + fill from similar neighbours", "paper", {"fill_colour": 12.0}),
    ("paper + match at 2x resolution", "paper", {"work_scale": 2.0}),
    ("paper + ORB instead of SIFT", "paper", {"detector": "orb", "n_features": 2000}),
    ("paper + edge-aware upsampling", "paper", {"upsample": "edge"}),
    ("paper + projective transfer", "paper", {"transfer": "projective", "min_matches": 12}),
    ("robust", "robust", {}),
    ("robust - projective transfer", "robust", {"transfer": "none"}),
    ("robust - background hole fill", "robust", {"hole_fill": "superpixel"}),
    ("robust, nearest-in-segment hole fill", "robust", {"hole_fill": "nearest"}),
    ("robust - photometric pick", "robust", {"photo_check": False}),
    ("robust - edge-aware upsampling", "robust", {"upsample": "nearest"}),
    ("robust - fill from similar neighbours", "robust", {"fill_colour": None}),
    ("robust, mean instead of median", "robust", {"aggregate": "mean"}),
    ("robust, plane per superpixel", "robust", {"aggregate": "plane"}),
    ("robust + reject edge/hole matches", "robust", {"edge_jump": 0.03}),
    ("robust + match at 2x resolution", "robust", {"work_scale": 2.0}),
    ("robust, SIFT instead of ORB", "robust", {"detector": "sift", "n_features": 0}),
    ("robust, SLIC at full size, 10 it", "robust", {"slic_scale": 1.0, "slic_iterations": 10}),
    ("robust, SLIC 3 iterations", "robust", {"slic_iterations": 3}),
    ("robust + 3x3 median denoise", "robust", {"denoise": 3}),
    ("robust, 300 superpixels", "robust", {"superpixels": 300}),
    ("robust, F-RANSAC off", "robust", {"ransac": "none"}),
]


def ablation(scenes, variants=ABLATION) -> None:
    """Print one row per variant: mean good rate (clean, degraded) and the worst per-scene ratio
    to its starting preset."""
    base_rows = {}
    print("| variant | good rate clean | good rate degraded | worst scene vs start |")
    print("| --- | ---: | ---: | ---: |")
    for label, preset, opts in variants:
        rows = evaluate([("feature", preset)], scenes, CONDITIONS, opts)
        key = {(r["scene"], r["condition"]): r["good_rate"] for r in rows}
        if not opts:
            base_rows[preset] = key
        base = base_rows[preset]
        worst = min(key[k] / base[k] for k in key if base[k] > 0)
        means = [np.mean([r["good_rate"] for r in rows if r["condition"] == c]) for c in CONDITIONS]
        print(f"| {label} | {means[0]:.3f} | {means[1]:.3f} | {worst:.2f} |", flush=True)


def outlier_table(rows, tolerance: float = 0.10) -> dict:
    """Print, per method, the six-scene means of clean and each outlier condition (coverage,
    AbsRel, good rate, RMSE) with the ratio to clean, and the worst scene's ratios; True when
    every outlier condition keeps the mean AbsRel and good rate within ``tolerance`` of clean
    (AbsRel may not rise, good rate may not fall, by more), per method: {method: bool}."""
    print(
        "| method | condition | coverage | AbsRel | good rate | RMSE m | AbsRel ÷ clean | "
        "good rate ÷ clean | worst scene AbsRel ÷ / good ÷ |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    ok = {}
    for meth in dict.fromkeys(r["method"] for r in rows):
        ok[meth] = True
        mine = [r for r in rows if r["method"] == meth]
        clean = {r["scene"]: r for r in mine if r["condition"] == "clean"}
        for cond in dict.fromkeys(r["condition"] for r in mine):
            sel = [r for r in mine if r["condition"] == cond]
            mean = {
                k: float(np.mean([r[k] for r in sel]))
                for k in sel[0]
                if k not in ("scene", "condition", "method")
            }
            c0 = {k: float(np.mean([r[k] for r in clean.values()])) for k in mean}
            ra, rg = mean["abs_rel"] / c0["abs_rel"], mean["good_rate"] / c0["good_rate"]
            wa = max(r["abs_rel"] / clean[r["scene"]]["abs_rel"] for r in sel)
            wg = min(r["good_rate"] / clean[r["scene"]]["good_rate"] for r in sel)
            if cond != "clean":
                ok[meth] &= ra <= 1 + tolerance and rg >= 1 - tolerance
            print(
                f"| {meth} | {cond} | {mean['coverage']:.3f} | {mean['abs_rel']:.4f} | "
                f"{mean['good_rate']:.3f} | {mean['rmse']:.3f} | {ra:.2f} | {rg:.3f} | "
                f"{wa:.2f} / {wg:.3f} |"
            )
    return ok


def main(argv=None) -> int:
    import yaml

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenes", default=",".join(DEV_SCENES))
    p.add_argument("--methods", default=DEFAULT_METHODS)
    p.add_argument("--conditions", default=",".join(CONDITIONS))
    p.add_argument(
        "--textures",
        default="original",
        help=f"texture variants, comma-separated: {', '.join(TEXTURES)} (default original)",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", help="also write the rows as JSON here")
    p.add_argument("--ablation", action="store_true", help="the feature ablation table instead")
    p.add_argument(
        "--outliers",
        action="store_true",
        help="clean against each outlier condition, with ratios (--methods default: "
        "feature:paper,feature:robust,auto)",
    )
    p.add_argument(
        "--max-depth",
        type=lambda v: None if v == "none" else float(v),
        default=MAX_DEPTH_M,
        metavar="M",
        help="RealSense depth beyond this is unknown before any method sees it, as `rigkit fit "
        f"--max-depth` reads it (default {MAX_DEPTH_M:g}; none: the library on raw depth)",
    )
    a = p.parse_args(argv)
    if a.ablation:
        ablation(a.scenes.split(","))
        return 0
    extra = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in a.set)}
    if a.outliers:
        methods = a.methods if a.methods != DEFAULT_METHODS else "feature:paper,feature:robust,auto"
        rows = evaluate(
            method_specs(methods), a.scenes.split(","), ("clean", *OUTLIERS), extra, ("original",),
            a.max_depth,
        )  # fmt: skip
        print_table(rows)
        print()
        ok = outlier_table(rows)
        for meth, good in ok.items():
            print(f"{meth}: mean AbsRel and good rate within 10% of clean on both: {good}")
        if a.json:
            with open(a.json, "w") as f:
                json.dump(rows, f, indent=1)
        return 0
    rows = evaluate(
        method_specs(a.methods),
        a.scenes.split(","),
        a.conditions.split(","),
        extra,
        a.textures.split(","),
        a.max_depth,
    )
    print_table(rows)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
