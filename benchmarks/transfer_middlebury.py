"""Depth transfer between the two views of the Middlebury dev scenes: the real benchmark of the
``feature`` (and ``reproject``) methods.

The right view plays the RealSense: its colour at half size, its depth from its ground truth at
half size (nearest pixel), once clean and once through ``rigkit.synthetic.degrade_depth``. The
left view plays the mono camera at full size; its ground-truth depth is the reference. For each
method / preset and scene it prints coverage (share of ground-truth pixels that got a depth),
AbsRel (over covered pixels) and good rate (share of ground-truth pixels within 5%; missing
counts as not good), from ``rigkit.evaluate.depth_metrics``.

usage: .venv/bin/python benchmarks/transfer_middlebury.py [--scenes cones,teddy]
           [--methods feature:paper,feature:robust,reproject] [--set KEY=VALUE ...] [--json out]
       .venv/bin/python benchmarks/transfer_middlebury.py --ablation   (docs/feature.md table)
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from rigkit.compare import realsense_view
from rigkit.datasets import DEV_SCENES, load_scene
from rigkit.evaluate import depth_metrics
from rigkit.fit import FITTERS

CONDITIONS = ("clean", "degraded")


def realsense_inputs(scene, condition: str = "clean", seed: int = 0):
    """(mono BGR full size, RealSense colour half size, RealSense depth half size, rig with
    cameras mono + realsense) for one scene; ``condition`` is "clean" or "degraded".
    The frame is ``rigkit.compare.realsense_view``, as in the demo and docs/comparison.md."""
    f = realsense_view(scene, scale=0.5, degrade=condition == "degraded", seed=seed)
    return f.mono, f.rs_color, f.rs_depth, f.rig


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


def evaluate(specs, scenes, conditions=CONDITIONS, extra: dict | None = None) -> list[dict]:
    """Run every (method, preset) on every scene and condition; one dict of metrics per run."""
    rows = []
    for name in scenes:
        scene = load_scene(name)
        for cond in conditions:
            mono, color, depth, rig = realsense_inputs(scene, cond)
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
                        "scene": name,
                        "condition": cond,
                        "method": method + (f":{preset}" if preset else ""),
                        "coverage": m["coverage"],
                        "abs_rel": m["abs_rel"],
                        "good_rate": m["good_rate"],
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
    print("\nmean good rate (clean / degraded):")
    for meth in methods:
        vals = [
            np.mean([r["good_rate"] for r in rows if r["method"] == meth and r["condition"] == c])
            for c in CONDITIONS
        ]
        print(f"  {meth:20s} {vals[0]:.3f} / {vals[1]:.3f}")
    if len(methods) >= 2:
        base = methods[0]
        print(f"\ngood-rate ratio to {base} per scene (clean | degraded):")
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
                parts.append(f"{r['scene']}/{r['condition'][0]} {ratio:.2f}")
            print(f"  {meth}: " + ", ".join(parts))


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


def main(argv=None) -> int:
    import yaml

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenes", default=",".join(DEV_SCENES))
    p.add_argument("--methods", default="feature:paper,feature:robust,reproject")
    p.add_argument("--conditions", default=",".join(CONDITIONS))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", help="also write the rows as JSON here")
    p.add_argument("--ablation", action="store_true", help="the feature ablation table instead")
    a = p.parse_args(argv)
    if a.ablation:
        ablation(a.scenes.split(","))
        return 0
    extra = {k: yaml.safe_load(v) for k, v in (s.split("=", 1) for s in a.set)}
    rows = evaluate(method_specs(a.methods), a.scenes.split(","), a.conditions.split(","), extra)
    print_table(rows)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
