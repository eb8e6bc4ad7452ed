"""Issue 14, case 5, through the commands a user types: 2% of the RealSense depth pixels set to
20-80 m (and, with --max-depth past them, so that the read does not drop them first), or to
0.3-10 m like flying pixels; ``rigkit fit --method feature --preset robust`` must not spread
them, and ``rigkit eval`` against the exact truth shows it. (The library-level figures on the
dev scenes: tests/fit/test_feature_outliers.py and benchmarks/transfer_middlebury.py.)"""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from rigkit import synthetic as syn
from rigkit.io import write_image


@functools.cache
def _frame():
    """mono 320x240 + RealSense 160x120 of the default scene, and the mono's true depth."""
    rig = syn.example_rig(mono_size=(320, 240), rs_size=(160, 120))
    scene = syn.default_scene()
    mono, truth = syn.render(scene, rig["mono"])
    T = rig.pose("realsense")
    color, depth = syn.render(scene, rig["realsense"], T[:3, :3], T[:3, 3])
    return mono, color, depth, truth


def _fit_and_eval(rigkit, root, depth, *extra):
    mono, color, _, truth = _frame()
    root.mkdir()
    write_image(root / "m.png", mono)
    write_image(root / "c.png", color)
    np.save(root / "d.npy", depth)
    np.save(root / "truth.npy", truth)
    r = rigkit("fit", "--method", "feature", "--preset", "robust", "--image", root / "m.png",
               "--color", root / "c.png", "--depth", root / "d.npy", "--out", root / "o.npy",
               *extra)  # fmt: skip
    assert r.rc == 0, r.err
    r = rigkit("eval", "--pred", root / "o.npy", "--gt", root / "truth.npy",
               "--json", root / "m.json")  # fmt: skip
    assert r.rc == 0, r.err
    return json.loads((root / "m.json").read_text())["overall"], np.load(root / "o.npy")


@pytest.mark.parametrize(("near", "far", "extra"), [(20.0, 80.0, ["--max-depth", "100"]),
                                                    (0.3, 10.0, [])])  # fmt: skip
def test_case5_robust_feature_does_not_spread_two_percent_outliers(
    tmp_path, rigkit, near, far, extra
):
    _, _, depth, truth = _frame()
    clean, _ = _fit_and_eval(rigkit, tmp_path / "clean", depth, *extra)
    noisy = syn.add_outliers(depth, 0.02, near, far, seed=1)
    got, out = _fit_and_eval(rigkit, tmp_path / "noisy", noisy, *extra)
    assert clean["abs_rel"] < 0.05
    assert got["abs_rel"] <= 1.1 * clean["abs_rel"] + 0.002
    assert got["good_rate"] >= 0.9 * clean["good_rate"]
    if near > 10:  # not one pixel carries a depth past the scene's farthest surface
        assert np.nanmax(out) <= np.nanmax(truth) * 1.05
