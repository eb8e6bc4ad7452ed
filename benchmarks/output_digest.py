"""A digest of every method's output on the dev scenes: a refactor that should change no pixel
is checked by running this before and after and comparing the lines (``diff``).

For each Middlebury dev scene, clean and degraded (``rigkit.compare.realsense_view``, seed 0),
it runs every method of ``rigkit.compare.METHODS`` (reproject, reproject-fill, feature-paper,
feature-robust, auto) and stereo (each preset, the data set's disparity range), and prints one
line per (scene, input, method): the first 16 hex digits of the SHA-256 of the depth map's
float32 bytes (NaN included) and of the support codes, and the share of pixels with depth.
No timing: the lines are the same on any machine load.

    .venv/bin/python benchmarks/output_digest.py [--data ../shared/data] [--scenes cones,art]
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from rigkit.compare import realsense_view, run_fitters, stereo_depth
from rigkit.datasets import DEV_SCENES, find_data_root, load_scene


def digest(a: np.ndarray | None) -> str:
    if a is None:
        return "-" * 16
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", default=None, help="the shared data folder")
    ap.add_argument("--scenes", default=",".join(DEV_SCENES))
    a = ap.parse_args()
    root = a.data or find_data_root()
    print("scene       input     method          depth            support          coverage")
    for name in a.scenes.split(","):
        scene = load_scene(name, root)
        for degrade in (False, True):
            frame = realsense_view(scene, degrade=degrade, seed=0)
            results = run_fitters(frame, warm_up=False)
            for preset in ("fast", "balanced", "quality"):
                results[f"stereo-{preset}"] = {"depth": stereo_depth(scene, preset)[0]}
            for label, r in results.items():
                d = r["depth"]
                print(
                    f"{name:11s} {'degraded' if degrade else 'clean':9s} {label:15s} "
                    f"{digest(d)} {digest(r.get('support'))} {np.isfinite(d).mean():.6f}"
                )


if __name__ == "__main__":
    main()
