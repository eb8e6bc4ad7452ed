"""Far outliers and flying pixels in the RealSense depth: the ``feature`` method must not spread
a depth its neighbours do not corroborate, nor one beyond ``max_depth``.

Synthetic scenes with exact ground truth; 2% of the RealSense depth pixels replaced by random
depths (``rigkit.synthetic.add_outliers``), as in benchmarks/transfer_middlebury.py --outliers.
"""

from __future__ import annotations

import numpy as np
import pytest

from rigkit import synthetic as sy
from rigkit.evaluate import depth_metrics
from rigkit.fit import FITTERS
from rigkit.matching import corroborated_depth


@pytest.fixture(scope="module")
def clean_metrics(frame):
    mono, color, depth, mono_z = frame
    return depth_metrics(FITTERS["feature"]().fit(mono, color, depth).depth, mono_z)


def _step_depth():
    """60 x 80: a slanted floor-like plane (1.5-3 m) with a 2 x 2 box corner at 1 m and a one
    pixel wide pole at 1.2 m in front of it."""
    rows = np.linspace(3.0, 1.5, 60, dtype=np.float32)[:, None]
    z = np.repeat(rows, 80, axis=1)
    z[20:40, 30:50] = 1.0  # a box: its corners have 3 neighbours on it
    z[5:55, 10] = 1.2  # a pole one pixel wide: 2 neighbours on it
    return z


def _noisy_step():
    """(true depth, with 2% in-range and 2% far outliers, mask of the outliers that matter:
    off by over 5% from the true depth of every pixel in their 3 x 3 window; one that lands on
    a neighbouring surface's depth is a plausible reading)."""
    z = _step_depth()
    noisy = sy.add_outliers(z, 0.02, 0.3, 10.0, seed=3)
    noisy = sy.add_outliers(noisy, 0.02, 20.0, 80.0, seed=4)
    pad = np.pad(z, 1, mode="edge")
    near = [pad[dy : dy + 60, dx : dx + 80] for dy in range(3) for dx in range(3)]
    bad = np.min([np.abs(noisy - n) / n for n in near], axis=0) > 0.05
    assert bad.sum() > 150  # the test has outliers to find
    return z, noisy, bad, near


def test_isolated_outliers_are_replaced_by_their_neighbours_and_the_rest_kept_exactly():
    z, noisy, bad, near = _noisy_step()
    got, n = corroborated_depth(noisy, "neighbours", 0.05, 2, max_depth=None)
    # an outlier inside a surface now holds that surface's depth; one at an edge, where the
    # neighbours disagree, is unknown: nothing in between is made up
    err = np.min([np.abs(got - m) / m for m in near], axis=0)
    assert np.all((err[bad] < 0.01) | np.isnan(got[bad]))
    assert np.isfinite(got[bad]).mean() > 0.8
    assert np.isfinite(got).mean() > 0.99
    clean = noisy == z
    assert np.mean(got[clean] == z[clean]) > 0.98  # measurements are kept, never smoothed
    assert got[20, 30] == 1.0 and got[39, 49] == 1.0 and got[30, 10] == np.float32(1.2)
    assert bad.sum() <= n <= (noisy != z).sum() + 0.01 * z.size


def test_drop_makes_uncorroborated_pixels_unknown_and_keeps_corners_and_thin_lines():
    z, noisy, bad, _ = _noisy_step()
    got, n = corroborated_depth(noisy, "drop", 0.05, 2, max_depth=None)
    assert np.isnan(got[bad]).all()
    kept = np.isfinite(got)
    assert np.array_equal(got[kept], noisy[kept])
    assert kept[noisy == z].mean() > 0.97
    assert kept[20, 30] and kept[39, 49] and kept[30, 10]  # box corners (3), the pole (2)
    assert n == int(np.isfinite(noisy).sum() - kept.sum())


def test_range_test_only_and_the_median_baseline():
    z = _step_depth()
    z[0, 0] = 30.0
    got, dropped = corroborated_depth(z, "none", max_depth=20.0)
    assert np.isnan(got[0, 0]) and dropped == 1 and np.isfinite(got).sum() == z.size - 1
    z[5, 5] = 9.0  # an isolated in-range outlier: the 3x3 median replaces it
    med, _ = corroborated_depth(z, "median3", max_depth=20.0)
    assert med[5, 5] == pytest.approx(z[4, 5], rel=0.02)
    with pytest.raises(ValueError, match="outlier_test"):
        corroborated_depth(z, "mean")
    for kw, name in [({"tol": 0}, "outlier_tol"), ({"agree": 9}, "outlier_agree")]:
        with pytest.raises(ValueError, match=name):
            corroborated_depth(z, **kw)
    with pytest.raises(ValueError, match="max_depth"):
        corroborated_depth(z, max_depth=-1.0)
    with pytest.raises(ValueError, match="depth"):
        corroborated_depth(z[0])


@pytest.mark.parametrize("near, far", [(20.0, 80.0), (0.3, 10.0)], ids=["far", "in_range"])
def test_robust_does_not_spread_two_percent_outliers(frame, clean_metrics, near, far):
    mono, color, depth, mono_z = frame
    noisy = sy.add_outliers(depth, 0.02, near, far, seed=1)
    res = FITTERS["feature"]().fit(mono, color, noisy)
    m = depth_metrics(res.depth, mono_z)
    # nothing beyond the scene (an outlier within outlier_tol, 5%, of the truth is accepted)
    assert np.nanmax(res.depth) <= np.nanmax(mono_z) * 1.06
    assert m["abs_rel"] <= clean_metrics["abs_rel"] * 1.1 + 1e-3
    assert m["good_rate"] >= clean_metrics["good_rate"] * 0.98
    assert m["coverage"] >= clean_metrics["coverage"] - 0.01
    assert res.info["depth_outliers"] >= 0.9 * 0.02 * np.isfinite(depth).sum()


def test_without_the_tests_far_outliers_spread(frame, clean_metrics):
    """What the tests guard against (issue 14): far depths carried and spread by the holes."""
    mono, color, depth, mono_z = frame
    noisy = sy.add_outliers(depth, 0.02, 20.0, 80.0, seed=1)
    res = FITTERS["feature"](outlier_test="none", max_depth=None).fit(mono, color, noisy)
    assert np.sum(res.depth > 10) > 0.002 * res.depth.size  # 700 of 120,000 pixels here
    assert depth_metrics(res.depth, mono_z)["abs_rel"] > 5 * clean_metrics["abs_rel"]


def test_paper_preset_drops_far_matches_beyond_max_depth(frame):
    mono, color, depth, mono_z = frame
    noisy = sy.add_outliers(depth, 0.02, 20.0, 80.0, seed=1)
    res = FITTERS["feature"](preset="paper").fit(mono, color, noisy)
    assert np.nanmax(res.depth) <= np.nanmax(mono_z) * 1.05


def test_cli_max_depth_reaches_the_feature_fitter(frame, tmp_path):
    """`rigkit fit --max-depth` sets the fitter's own range test too: a far wall the user asks
    for is kept, and beyond the default 20 m nothing comes through."""
    import yaml

    from rigkit import io
    from rigkit.cli import main

    mono, color, depth, _ = frame
    far = (depth * 10).astype(np.float32)  # the same scene ten times larger: up to 40 m
    io.write_image(tmp_path / "mono.png", mono)
    io.write_image(tmp_path / "color.png", color)
    np.save(tmp_path / "depth.npy", far)
    args = ["fit", "--method", "feature", "--image", str(tmp_path / "mono.png")]
    args += ["--color", str(tmp_path / "color.png"), "--depth", str(tmp_path / "depth.npy")]
    assert main(args + ["--out", str(tmp_path / "a.npy")]) == 0
    # (max_depth bounds the RealSense depth; the mono camera, turned 2°, sees it up to 5% off)
    assert 15.0 < np.nanmax(np.load(tmp_path / "a.npy")) <= 20.0 * 1.06
    assert main(args + ["--out", str(tmp_path / "b.npy"), "--max-depth", "50"]) == 0
    assert np.nanmax(np.load(tmp_path / "b.npy")) > 35.0
    conf = yaml.safe_load((tmp_path / "b.conf.yaml").read_text())
    assert conf["conf"]["max_depth"] == 50.0 and conf["max_depth_m"] == 50.0


def test_real_d435_frame_is_kept_nearly_exactly_unlike_the_median_baseline(data_root):
    """On the real recording the neighbour test touches 0.01% of the measured pixels (and fills
    one-pixel holes inside surfaces); the 3x3 median moves over 5% of them (docs/feature.md)."""
    from rigkit.io.realsense import Recording

    rec = Recording(data_root / "realsense" / "single_depth_color_640x480.bag")
    d = next(iter(rec.frames(color=False))).depth
    known = np.isfinite(d)
    z, n = corroborated_depth(d, "neighbours", 0.05, 2, 20.0)
    assert n < 0.001 * known.sum()
    assert np.mean(z[known] == d[known]) > 0.999
    new = np.isfinite(z) & ~known
    assert 0 < new.sum() < 0.01 * d.size  # isolated holes only, nothing grown at borders
    med, _ = corroborated_depth(d, "median3", 0.05, 2, 20.0)
    with np.errstate(invalid="ignore"):
        moved = known & ~(np.abs(med - d) <= 0.001 * d)
    assert moved.mean() > 0.03


def test_max_depth_default_is_the_readers():
    """feature_options copies the constant (it imports only the standard library)."""
    from rigkit.fit import feature_options
    from rigkit.io.realsense_frames import MAX_DEPTH_M

    assert feature_options.MAX_DEPTH_M == MAX_DEPTH_M
    assert FITTERS["feature"]().conf["max_depth"] == MAX_DEPTH_M
    assert FITTERS["feature"](preset="paper").conf["outlier_test"] == "neighbours"
