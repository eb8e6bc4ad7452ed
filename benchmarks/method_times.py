"""CPU time of feature (robust, paper) and stereo (fast, balanced) on the demo frame, this tree
against another rigkit tree, in alternating processes: the "times within 5 %" check of a
refactor (issue 13).

usage: .venv/bin/python benchmarks/method_times.py --baseline DIR [--rounds 5]

DIR is another rigkit checkout (``git worktree add --detach /tmp/base 030f614``). Each round runs
one process on DIR's rigkit and one on this tree's, alternately; each process times every case
(medians of 15 feature / 9 stereo calls, ``time.process_time``, OpenCV on one thread so the
second core's load does not enter). The outlier stage that issue 14 added to feature is left out
(``outlier_test="none"``) where the tree knows it, so the figure is the refactor's alone. Prints
the median over rounds of each case, and the ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def measure() -> dict:
    import cv2
    import numpy as np

    from rigkit.compare import realsense_view
    from rigkit.datasets import bundled_scene
    from rigkit.fit import FITTERS
    from rigkit.rig import Rig
    from rigkit.stereo import StereoPipeline

    cv2.setNumThreads(1)
    fr = realsense_view(bundled_scene(), scale=0.5, degrade=True, seed=0)

    def med(f, n):
        f()
        ts = []
        for _ in range(n):
            t = time.process_time()
            f()
            ts.append(time.process_time() - t)
        return 1000 * statistics.median(ts)

    out = {}
    for preset in ("robust", "paper"):
        try:
            fit = FITTERS["feature"](preset=preset, outlier_test="none")
        except Exception:  # a tree from before the outlier stage
            fit = FITTERS["feature"](preset=preset)
        out[f"feature {preset}"] = med(
            lambda fit=fit: fit.fit(fr.mono, fr.rs_color, fr.rs_depth, fr.rig), 15
        )
    s = bundled_scene()
    cam = fr.rig["mono"]
    rig = Rig({"left": cam, "right": cam}, {"right": (np.eye(3), [-0.193, 0, 0])}, "left")
    for preset in ("fast", "balanced"):
        pipe = StereoPipeline(rig, rectified=True, preset=preset, options={"near": 1, "far": 20})
        out[f"stereo {preset}"] = med(lambda pipe=pipe: pipe.process(s.left, s.right), 9)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", help="another rigkit tree to compare with")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.measure or not a.baseline:
        print(json.dumps(measure()))
        return 0
    runs = {"before": [], "after": []}
    for _ in range(a.rounds):
        for label, tree in (("before", a.baseline), ("after", str(REPO))):
            env = dict(os.environ, PYTHONPATH=tree)
            r = subprocess.run(
                [sys.executable, __file__, "--measure"], env=env, capture_output=True, text=True
            )
            runs[label].append(json.loads(r.stdout.strip().splitlines()[-1]))
    print(f"{a.rounds} rounds; load average {os.getloadavg()[0]:.1f}")
    print("| case | before ms | after ms | after / before |\n| --- | ---: | ---: | ---: |")
    for k in runs["before"][0]:
        b = statistics.median(r[k] for r in runs["before"])
        n = statistics.median(r[k] for r in runs["after"])
        print(f"| {k} | {b:.1f} | {n:.1f} | {n / b:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
