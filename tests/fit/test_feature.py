"""The calibration-free ``feature`` method: the paper's steps, the robust transfer, failure modes.

Synthetic scenes give exact ground truth (a rotated, offset RealSense with other intrinsics);
one real Middlebury scene guards the benchmark figures in docs/feature.md with tolerances.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigkit import synthetic as sy
from rigkit.errors import RigkitError
from rigkit.evaluate import depth_metrics
from rigkit.fit import FITTERS, Support
from rigkit.fit import _superpixel as sp
from rigkit.transfer import resect, transfer_depth

REPO = Path(__file__).resolve().parents[2]


def test_feature_is_registered_with_presets_and_robust_default():
    cls = FITTERS["feature"]
    assert cls.needs_color and set(cls.presets) >= {"paper", "robust"}
    assert cls().conf["preset"] == "robust"
    assert cls(preset="paper").conf["aggregate"] == "mean"


def test_paper_preset_fills_superpixels_with_constant_depth(frame):
    mono, color, depth, mono_z = frame
    res = FITTERS["feature"](preset="paper").fit(mono, color, depth)
    assert res.depth.shape == mono.shape[:2] and res.depth.dtype == np.float32
    labels = res.info["diagnostics"]["labels"]
    # Step 4: one value per superpixel (at the working size, before the enlargement)
    work = res.info["diagnostics"]["depth_small"]
    for lab in np.unique(labels)[:50]:
        vals = work[labels == lab]
        assert np.all(np.isnan(vals)) or np.nanmax(vals) - np.nanmin(vals) < 1e-5
    codes = set(np.unique(res.support).tolist())
    assert codes <= {Support.UNKNOWN, Support.OBSERVED, Support.FILLED}
    assert Support.OBSERVED in codes and Support.FILLED in codes
    m = depth_metrics(res.depth, mono_z)
    assert 0.2 < m["coverage"] < 0.9  # superpixels without matches stay unknown
    assert m["median_rel"] < 0.05


def test_robust_preset_transfers_dense_depth_without_calibration(frame):
    mono, color, depth, mono_z = frame
    res = FITTERS["feature"]().fit(mono, color, depth)
    m = depth_metrics(res.depth, mono_z)
    assert m["coverage"] > 0.95
    assert m["good_rate"] > 0.9
    assert m["median_rel"] < 0.01
    assert res.info["resection_rms_px"] < 1.5
    assert (res.support == Support.OBSERVED).mean() > 0.7


def test_fill_false_keeps_only_observed_pixels_and_cli_fill_flag_is_accepted(frame):
    mono, color, depth, _ = frame
    res = FITTERS["feature"](fill=False).fit(mono, color, depth)
    assert set(np.unique(res.support).tolist()) <= {Support.UNKNOWN, Support.OBSERVED}
    assert np.array_equal(np.isfinite(res.depth), res.support == Support.OBSERVED)
    assert FITTERS["feature"](fill=True).conf["fill"] is True  # what `rigkit fit --fill` passes


def test_flat_scene_falls_back_to_a_homography_transfer():
    rig = sy.example_rig(mono_size=(400, 300), rs_size=(320, 240))
    wall = [sy.plane([0, 0, 2.0], np.eye(3), 4.0, 3.0, seed=3)]
    mono, mono_z = sy.render(wall, rig["mono"])
    T = rig.pose("realsense")
    color, depth = sy.render(wall, rig["realsense"], T[:3, :3], T[:3, 3])
    res = FITTERS["feature"]().fit(mono, color, depth)
    assert res.info["transfer_model"] == "homography"
    m = depth_metrics(res.depth, mono_z)
    assert m["coverage"] > 0.95 and m["abs_rel"] < 0.03  # same-depth assumption: ~1% off


def test_textureless_input_warns_and_returns_all_unknown(caplog):
    mono = np.full((240, 320, 3), 128, np.uint8)
    color = np.full((120, 160, 3), 128, np.uint8)
    depth = np.full((120, 160), 2.0, np.float32)
    for preset in ("paper", "robust"):
        with caplog.at_level(logging.WARNING, logger="rigkit.fit.feature"):
            res = FITTERS["feature"](preset=preset).fit(mono, color, depth)
        assert np.isnan(res.depth).all()
        assert (res.support == Support.UNKNOWN).all()
        assert "all unknown" in caplog.text


def test_low_texture_retry_with_sift_pools_matches_and_beats_paper(frame):
    mono, color, depth, mono_z = frame
    # a strong blur leaves ORB few corners: robust retries with SIFT and pools both sets
    blur = [cv2.GaussianBlur(im, (0, 0), 0.008 * im.shape[1]) for im in (mono, color)]
    rob = FITTERS["feature"]().fit(blur[0], blur[1], depth)
    pap = FITTERS["feature"](preset="paper").fit(blur[0], blur[1], depth)
    assert rob.info["retry"]["detector"] == "sift"
    assert rob.info["matches_with_depth"] > rob.info["retry"]["before"]
    g_rob = depth_metrics(rob.depth, mono_z)["good_rate"]
    assert g_rob > 0.8 and g_rob >= depth_metrics(pap.depth, mono_z)["good_rate"]
    assert "retry" not in FITTERS["feature"]().fit(mono, color, depth).info  # textured: one pass


def test_no_transfer_falls_back_to_the_papers_superpixel_fill_not_all_unknown(frame):
    mono, color, depth, mono_z = frame
    # min_matches above any match count: no resection; the matches still fill superpixels
    res = FITTERS["feature"](min_matches=10**6).fit(mono, color, depth)
    assert res.info["transfer_model"] == "superpixels (paper)"
    m = depth_metrics(res.depth, mono_z)
    assert m["coverage"] > 0.3 and m["median_rel"] < 0.05
    work = res.info["diagnostics"]["depth_small"]
    labels = res.info["diagnostics"]["labels"]
    assert labels.max() + 1 < 100  # the paper's ~50 superpixels, not robust's 600
    for lab in np.unique(labels)[:20]:  # one mean per superpixel, as in the paper
        vals = work[labels == lab]
        assert np.all(np.isnan(vals)) or np.nanmax(vals) - np.nanmin(vals) < 1e-5


def test_aspect_ratio_mismatch_refused_by_paper_handled_by_robust(frame):
    mono, color, depth, _ = frame
    wide = cv2.resize(mono, (480, 270))  # 16:9 against the RealSense's 4:3
    with pytest.raises(RigkitError, match="aspect ratio"):
        FITTERS["feature"](preset="paper").fit(wide, color, depth)
    res = FITTERS["feature"]().fit(wide, color, depth)
    assert res.depth.shape == (270, 480)


def test_bad_inputs_are_refused_with_named_argument(frame):
    mono, color, depth, _ = frame
    f = FITTERS["feature"]()
    with pytest.raises(RigkitError, match="colour"):
        f.fit(mono, None, depth)
    with pytest.raises(ValueError, match="rs_depth"):
        f.fit(mono, color, depth[:100])
    with pytest.raises(ValueError, match="unknown option"):
        FITTERS["feature"](no_such_option=1)


def test_preview_shows_matches_superpixels_and_depth(frame):
    mono, color, depth, _ = frame
    f = FITTERS["feature"]()
    res = f.fit(mono, color, depth)
    img = f.preview(res, mono, color, depth)
    # captioned 360-px tiles, then the depth colour bar (rigkit.viz: a 58-px key) under them
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[0] == 28 + 360 + 58
    assert img.shape[1] > 4 * 360  # matches (two images) + superpixels + result + RealSense


def test_resect_recovers_a_known_projection_and_refuses_a_plane():
    rng = np.random.default_rng(1)
    K = np.array([[300.0, 0, 160], [0, 310, 120], [0, 0, 1]])
    a = np.deg2rad(3)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    t = np.array([-0.05, 0.01, 0.0])
    X = np.column_stack([rng.uniform(-1, 1, 200), rng.uniform(-0.7, 0.7, 200)])
    Z = rng.uniform(1.0, 4.0, 200)
    pts3 = np.column_stack([X * Z[:, None], Z])
    rs = (pts3 @ K.T)[:, :2] / Z[:, None]
    cam = (pts3 @ R.T + t) @ K.T
    mono = cam[:, :2] / cam[:, 2:]
    mono[:20] += 30  # outliers
    res = resect(mono.astype(np.float32), rs.astype(np.float32), Z.astype(np.float32))
    assert res is not None and res.inliers[20:].all() and not res.inliers[:20].any()
    assert res.rms < 1e-3
    # depth in the mono frame from the third row (scale fixed by the same-depth assumption)
    w3 = np.column_stack([rs * Z[:, None], Z, np.ones(200)]) @ res.P[2]
    ratio = w3[20:] / cam[20:, 2]
    assert np.ptp(ratio) < 1e-6 and abs(ratio.mean() - 1) < 0.02
    flat = resect(mono, rs, np.full(200, 2.0, np.float32))
    assert flat is None


def test_transfer_depth_keeps_the_nearest_surface():
    depth = np.full((40, 60), 3.0, np.float32)
    depth[10:20, 20:30] = 1.0
    P = np.hstack([np.eye(3), [[4.0], [0], [0]]])  # x_mono = x_rs + 4 / z
    out = transfer_depth(P, depth, (60, 40))
    assert np.nanmin(out) == pytest.approx(1.0) and out[15, 28] == pytest.approx(1.0)
    assert out[15, 5] == pytest.approx(3.0, rel=1e-5)


def test_region_statistics_match_numpy():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 5, (20, 30)).astype(np.int32)
    idx = rng.choice(600, 200, replace=False)
    z = rng.uniform(1, 3, 200).astype(np.float32)
    mean, cnt = sp.region_mean(labels, 6, idx, z)
    med, _ = sp.region_median(labels, 6, idx, z)
    lab = labels.ravel()[idx]
    for k in range(5):
        assert mean[k] == pytest.approx(z[lab == k].mean(), rel=1e-5)
        s = np.sort(z[lab == k])
        assert med[k] == s[(len(s) - 1) // 2]
    assert cnt[5] == 0 and np.isnan(mean[5]) and np.isnan(med[5])


def test_region_planes_fit_inverse_depth_exactly():
    labels = np.zeros((30, 40), np.int32)
    labels[:, 20:] = 1
    yy, xx = np.mgrid[0:30, 0:40]
    z = (1.0 / (0.01 * xx + 0.02 * yy + 0.5)).astype(np.float32)
    idx = np.arange(0, 1200, 7)
    coef, _ = sp.region_planes(labels, 2, idx, z.ravel()[idx])
    assert np.allclose(coef, [[0.01, 0.02, 0.5]] * 2, atol=1e-6)


def test_middlebury_cones_accuracy_guard(data_root):
    """Guards docs/feature.md: cones good rate paper ~0.5, robust ~0.9 and >= 1.5x paper."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    from transfer_middlebury import realsense_inputs

    from rigkit.datasets import load_scene

    scene = load_scene("cones", data_root)
    got = {}
    for cond in ("clean", "degraded"):
        mono, color, depth, _ = realsense_inputs(scene, cond)
        for preset in ("paper", "robust"):
            res = FITTERS["feature"](preset=preset).fit(mono, color, depth)
            got[cond, preset] = depth_metrics(res.depth, scene.depth_left)
    for cond in ("clean", "degraded"):
        paper, robust = got[cond, "paper"], got[cond, "robust"]
        assert 0.25 < paper["good_rate"] < 0.7
        assert robust["good_rate"] > 0.8
        assert robust["good_rate"] >= 1.5 * paper["good_rate"]
        assert robust["coverage"] > 0.9 and robust["abs_rel"] < 0.04


def _paper_fit_args(tmp_path, mono, color, depth) -> list[str]:
    """Write the three inputs into tmp_path; the ``rigkit fit`` arguments that read them."""
    from rigkit import io

    io.write_image(tmp_path / "mono.png", mono)
    io.write_image(tmp_path / "color.png", color)
    np.save(tmp_path / "depth.npy", depth)
    args = ["fit", "--method", "feature", "--preset", "paper"]
    return args + [
        "--image", str(tmp_path / "mono.png"),
        "--color", str(tmp_path / "color.png"),
        "--depth", str(tmp_path / "depth.npy"),
    ]  # fmt: skip


def test_cli_fit_feature_writes_depth_support_and_preview(frame, tmp_path):
    from rigkit.cli import main

    mono, color, depth, _ = frame
    rc = main(
        _paper_fit_args(tmp_path, mono, color, depth)
        + ["--out", str(tmp_path / "out.npy"), "--out-support", str(tmp_path / "support.png")]
        + ["--preview", str(tmp_path / "preview.png")]
    )
    assert rc == 0
    out = np.load(tmp_path / "out.npy")
    assert out.shape == mono.shape[:2]
    assert (tmp_path / "preview.png").is_file() and (tmp_path / "support.png").is_file()
    raw = cv2.imread(str(tmp_path / "support.png"), cv2.IMREAD_UNCHANGED)
    assert raw.ndim == 2 and raw.max() <= 4  # the codes, for programs
    pic = cv2.imread(str(tmp_path / "support.color.png"))  # and a picture, for people
    assert pic.shape[1] == raw.shape[1] and pic.shape[0] > raw.shape[0]  # legend below


def test_cli_refuses_aspect_mismatch_for_paper_in_one_sentence(frame, tmp_path, capsys):
    from rigkit.cli import main

    mono, color, depth, _ = frame
    args = _paper_fit_args(tmp_path, cv2.resize(mono, (480, 270)), color, depth)
    rc = main(args + ["--out", str(tmp_path / "out.npy")])
    err = capsys.readouterr().err
    assert rc != 0 and "aspect ratio" in err and "Traceback" not in err
    assert not (tmp_path / "out.npy").exists()
