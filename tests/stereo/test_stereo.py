"""rigkit.stereo: rectification of a synthetic non-rectified rig, disparity, depth, clouds, CLI,
and the real Middlebury figures the issue asks for (non-timed)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from rigkit import synthetic
from rigkit.camera import Camera
from rigkit.cli import main
from rigkit.datasets import load_scene
from rigkit.errors import InputError, RigkitError
from rigkit.evaluate import bad_pixel_rate, depth_metrics, nonoccluded_mask
from rigkit.rig import Rig
from rigkit.stereo import (
    RectificationCache,
    StereoPipeline,
    disparity,
    disparity_range,
    disparity_to_depth,
    point_cloud,
    q_matrix,
    rectify,
    resolve_conf,
)

W, H = 320, 240
F = 260.0
B = 0.1


def _rot(ax, ay, az):
    return cv2.Rodrigues(np.deg2rad([ax, ay, az]))[0]


def _camera(w=W, h=H, f=F, dist=()):
    return Camera(w, h, [[f, 0, (w - 1) / 2 + 3], [0, f, (h - 1) / 2 - 2], [0, 0, 1]], list(dist))


def _unrectified_rig(right_size=(W, H)):
    """Left at the origin; right 0.1 m to its right, turned ~1-2 degrees, both distorted."""
    rw, rh = right_size
    left = _camera(dist=[-0.08, 0.02, 0.001, -0.0005, 0.0])
    right = _camera(rw, rh, F * rw / W, dist=[-0.05, 0.01, -0.0008, 0.0006, 0.0])
    R = _rot(1.5, -1.0, 0.7)
    t = -R @ np.array([B, 0.0, 0.0])  # right centre at +B along the left camera's x
    return Rig({"left": left, "right": right}, {"right": (R, t)}, "left")


@pytest.fixture(scope="module")
def scene():
    return synthetic.default_scene(seed=3)


def _render_pair(scene, rig):
    left, z_left = synthetic.render(scene, rig["left"], supersample=2, background=90)
    R, t = rig.poses["right"]
    right, _ = synthetic.render(scene, rig["right"], R, t, supersample=2, background=90)
    return left, right, z_left


def _row_offsets(a, b):
    """y differences of SIFT matches (ratio test) between two images."""
    sift = cv2.SIFT_create()
    ka, da = sift.detectAndCompute(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), None)
    kb, db = sift.detectAndCompute(cv2.cvtColor(b, cv2.COLOR_BGR2GRAY), None)
    pairs = cv2.BFMatcher().knnMatch(da, db, k=2)
    good = [m for m, n in pairs if m.distance < 0.7 * n.distance]
    pa = np.array([ka[m.queryIdx].pt for m in good])
    pb = np.array([kb[m.trainIdx].pt for m in good])
    return pa[:, 1] - pb[:, 1], pa[:, 0] - pb[:, 0]


def _sample_map(maps, u, v):
    """Where a remap table sends rectified pixels (u, v): (N, 2) source pixels, bilinear."""
    mx, my = cv2.convertMaps(maps[0], maps[1], cv2.CV_32FC1)
    pu, pv = u.astype(np.float32)[None, :], v.astype(np.float32)[None, :]
    sx = cv2.remap(mx, pu, pv, cv2.INTER_LINEAR)[0]
    sy = cv2.remap(my, pu, pv, cv2.INTER_LINEAR)[0]
    return np.stack([sx, sy], axis=1)


@pytest.mark.parametrize("right_size", [(W, H), (W // 2, H // 2)], ids=["same-size", "half-size"])
def test_rectify_aligns_rows_of_a_rotated_distorted_pair_and_gives_true_depth(scene, right_size):
    rig = _unrectified_rig(right_size)
    cache = RectificationCache()
    rect = cache.get(rig)
    # exact geometry: a scene point seen at rectified-left (u, v) with true depth z must sit at
    # (u - fB/z, v) in the rectified right view, i.e. the right map sends that pixel to where
    # the real (distorted, rotated) right camera sees the point.
    _, z = synthetic.render(scene, Camera(W, H, rect.K), rect.R_left, np.zeros(3))
    v, u = np.mgrid[0:H:5, 0:W:5]
    u, v, z = u.ravel().astype(float), v.ravel().astype(float), z[::5, ::5].ravel()
    u_r = u - rect.fB / z
    ok = np.isfinite(z) & (u_r >= 0)
    u, v, z, u_r = u[ok], v[ok], z[ok], u_r[ok]
    X_rect = np.stack(
        [(u - rect.K[0, 2]) * z / rect.K[0, 0], (v - rect.K[1, 2]) * z / rect.K[1, 1], z], 1
    )
    X_left = X_rect @ rect.R_left  # R_left^T X_rect
    R, t = rig.poses["right"]
    seen_l = rig["left"].project(X_left)
    seen_r = rig["right"].project(X_left @ R.T + t)
    err_l = np.linalg.norm(_sample_map(rect.maps_left, u, v) - seen_l, axis=1)
    err_r = np.linalg.norm(_sample_map(rect.maps_right, u_r, v) - seen_r, axis=1)
    err_r *= W / right_size[0]  # in rectified (left-size) pixels
    assert ok.sum() > 1000
    assert np.percentile(err_l, 99) < 0.1
    assert np.percentile(err_r, 99) < 0.5

    # the same on images: SIFT matches of the rendered pair lie on one row after rectification
    left, right, z_left = _render_pair(scene, rig)
    lr, rr, rect2 = rectify(rig, left, right, cache=cache)
    assert rect2 is rect
    if right_size == (W, H):
        dy0, _ = _row_offsets(left, right)
        assert np.median(np.abs(dy0)) > 2.0  # the raw pair really is misaligned
    dy, dx = _row_offsets(lr, rr)
    inliers = np.abs(dy) < 5  # drop the odd false match
    assert inliers.sum() > 25
    assert np.median(np.abs(dy[inliers])) < 0.5
    assert np.median(dx[inliers]) > 0  # disparity is positive: x_left - x_right

    # depth: the pipeline on the raw pair against ground truth rendered on the rectified grid
    pipe = StereoPipeline(rig, options={"near": 0.7, "far": 6.0}, cache=cache)
    out = pipe.process(left, right)
    assert len(cache.entries) == 1  # the pipeline reused the maps rectify() built
    _, gt = synthetic.render(scene, Camera(W, H, rect.K), rect.R_left, np.zeros(3))
    m = depth_metrics(out.depth, gt)
    assert m["coverage"] > 0.8
    # most of the scene lies 2-4 m away, 7-14 px of disparity at this size: 0.2 px is 2-3%
    assert np.nanmedian(np.abs(out.disparity - rect.fB / gt)) < 0.25
    assert m["median_rel"] < 0.03
    assert m["delta1"] > 0.95
    # and back on the original (distorted) left camera's pixels
    m_left = depth_metrics(rect.to_left_grid(out.depth), z_left)
    assert m_left["coverage"] > 0.8
    assert m_left["median_rel"] < 0.03


def test_rectification_is_cached_per_camera_pair():
    rig = _unrectified_rig()
    cache = RectificationCache()
    a = cache.get(rig)
    assert cache.get(rig) is a
    moved = rig.with_camera("right", rig["right"], rig.poses["right"][0], [-0.2, 0, 0])
    assert cache.get(moved) is not a
    assert len(cache.entries) == 2


def test_rectify_refuses_a_vertical_pair_and_a_swapped_pair():
    cam = _camera()
    below = Rig({"left": cam, "right": cam}, {"right": (np.eye(3), [0, -0.1, 0])}, "left")
    with pytest.raises(RigkitError, match="vertically"):
        RectificationCache().get(below)
    swapped = Rig({"left": cam, "right": cam}, {"right": (np.eye(3), [0.1, 0, 0])}, "left")
    with pytest.raises(RigkitError, match="swap"):
        RectificationCache().get(swapped)


def _rectified_scene():
    """A fronto-parallel wall at 2 m and a box face at 1.2 m, seen by a pure-x rectified pair."""
    prims = [synthetic.plane([0, 0, 2.0], np.eye(3), 4.0, 3.0, seed=1)]
    prims += synthetic.box([0.1, 0.0, 1.3], [0.5, 0.4, 0.2], seed=2)  # front face at z = 1.2
    cam = _camera()
    rig = Rig({"left": cam, "right": cam}, {"right": (np.eye(3), [-B, 0, 0])}, "left")
    left, zl = synthetic.render(prims, cam, supersample=2)
    right, _ = synthetic.render(prims, cam, np.eye(3), [-B, 0, 0], supersample=2)
    return rig, left, right, zl


@pytest.fixture(scope="module")
def rectified():
    return _rectified_scene()


@pytest.mark.parametrize("preset", ["fast", "balanced", "quality"])
def test_presets_recover_depth_of_a_rectified_pair(rectified, preset):
    rig, left, right, zl = rectified
    out = StereoPipeline(rig, rectified=True, preset=preset, options={"near": 1, "far": 4})
    frame = out.process(left, right)
    assert frame.disparity.dtype == np.float32 and frame.depth.dtype == np.float32
    m = depth_metrics(frame.depth, zl)
    assert m["median_rel"] < 0.02
    assert m["coverage"] > 0.85
    # the first columns cannot be matched (x - d < 0): unknown is NaN, never 0 or "far"
    assert np.isnan(frame.disparity[:, :5]).all()
    assert np.isnan(frame.depth[:, :5]).all()
    assert ((frame.confidence >= 0) & (frame.confidence <= 1)).all()


def test_wls_filter_and_no_filter_options_run(rectified):
    rig, left, right, zl = rectified
    variants = ({"filter": "wls"}, {"filter": "none"}, {"matcher": "bm", "block_size": 7})
    for opts in (*variants, {"min_confidence": 1.0}):
        frame = StereoPipeline(rig, rectified=True, options={"near": 1, "far": 4, **opts}).process(
            left, right
        )
        assert depth_metrics(frame.depth, zl)["median_rel"] < 0.03, opts


def test_disparity_to_depth_follows_q_and_never_invents_depth():
    Q = q_matrix(500.0, 100.0, 80.0, 0.2, doffs=4.0)
    d = np.array([[96.0, 0.0, -4.0, -10.0, np.nan]], np.float32)
    z = disparity_to_depth(d, Q)
    assert z[0, 0] == pytest.approx(500 * 0.2 / 100.0, rel=1e-6)
    assert z[0, 1] == pytest.approx(500 * 0.2 / 4.0, rel=1e-6)
    assert np.isnan(z[0, 2:]).all()  # at or beyond infinity, and unknown: no epsilon
    xyz = cv2.reprojectImageTo3D(np.full((3, 4), 46.0, np.float32), Q)
    z2 = disparity_to_depth(np.full((3, 4), 46.0, np.float32), Q)
    np.testing.assert_allclose(xyz[:, :, 2], z2, rtol=1e-6)


def test_point_cloud_is_metric_and_in_the_left_camera_frame():
    Q = q_matrix(200.0, 9.5, 7.5, 0.1)
    d = np.full((16, 20), 10.0, np.float32)  # Z = 200 * 0.1 / 10 = 2 m everywhere
    d[0, 0] = np.nan
    pts, cols = point_cloud(d, Q, np.zeros((16, 20, 3), np.uint8))
    assert pts.shape == (16 * 20 - 1, 3) and cols.shape == pts.shape
    np.testing.assert_allclose(pts[:, 2], 2.0, rtol=1e-5)
    np.testing.assert_allclose(pts[-1, :2], [(19 - 9.5) * 2 / 200, (15 - 7.5) * 2 / 200], rtol=1e-5)
    R = _rot(0, 10, 0)
    rotated, _ = point_cloud(d, Q, R_left=R)
    np.testing.assert_allclose(rotated, pts @ R.astype(np.float32), atol=1e-5)


def test_disparity_range_from_focal_baseline_and_near_far():
    assert disparity_range(100.0, 0.0, 1.0, 10.0) == (10, 96)
    md, nd = disparity_range(999.4 * 0.193, 32.8, 3.0, 20.0)
    assert md == -24 and nd % 16 == 0 and md + nd >= 999.4 * 0.193 / 3 - 32.8
    with pytest.raises(InputError):
        disparity_range(100.0, 0.0, 2.0, 1.0)


def test_conf_rejects_unknown_preset_option_and_choice():
    with pytest.raises(InputError, match="preset"):
        resolve_conf("best")
    with pytest.raises(InputError, match="blocksize"):
        resolve_conf("balanced", {"blocksize": 5})
    with pytest.raises(InputError, match="filter"):
        resolve_conf("balanced", {"filter": "magic"})
    with pytest.raises(InputError, match="min_disparity"):
        disparity(np.zeros((8, 8), np.uint8), np.zeros((8, 8), np.uint8))


def test_cli_writes_a_cloud_open3d_reads_back_at_metric_scale(rectified, tmp_path):
    from rigkit.io.cloud import read_ply

    rig, left, right, zl = rectified
    rig.save(tmp_path / "rig.yaml")
    cv2.imwrite(str(tmp_path / "l.png"), left)
    cv2.imwrite(str(tmp_path / "r.png"), right)
    out = tmp_path / "out"
    argv = ["stereo", "--rig", str(tmp_path / "rig.yaml"), "--left", str(tmp_path / "l.png")]
    argv += ["--right", str(tmp_path / "r.png"), "--rectified", "--near", "1", "--far", "4"]
    argv += ["--out-cloud", str(out / "c.ply"), "--out-depth", str(out / "z.npy")]
    argv += ["--out-disparity", str(out / "d.pfm"), "--preview", str(out / "p.png")]
    assert main(argv) == 0
    pts, cols = read_ply(out / "c.ply")
    assert pts.shape[0] > 0.8 * W * H and cols is not None
    z = pts[:, 2]
    near_wall = np.abs(z - 2.0) < 0.04
    near_box = np.abs(z - 1.2) < 0.024
    assert (near_wall | near_box).mean() > 0.9  # 2% of the true depths
    assert near_box.mean() > 0.05
    # x at metric scale: the wall's width in view is 2 m * W / f
    wall_x = pts[near_wall, 0]
    assert wall_x.max() - wall_x.min() == pytest.approx(2.0 * (W - 1) / F, rel=0.15)
    (record,) = out.glob("*.conf.yaml")  # the resolved conf and the rectified camera, beside them
    assert "rectified_camera" in yaml.safe_load(record.read_text())


def test_cli_refuses_a_run_without_outputs(rectified, tmp_path, capsys):
    rig, left, right, _ = rectified
    rig.save(tmp_path / "rig.yaml")
    cv2.imwrite(str(tmp_path / "l.png"), left)
    argv = ["stereo", "--rig", str(tmp_path / "rig.yaml"), "--left", str(tmp_path / "l.png")]
    assert main([*argv, "--right", str(tmp_path / "l.png")]) == 2
    assert "at least one" in capsys.readouterr().err


# -- real data: the figures of the issue, without timing -------------------------------------
def _sample_baseline(left, right, nd):
    """OpenCV's samples/python/stereo_match.py settings (window 3), same disparity range."""
    m = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=nd,
        blockSize=3,
        P1=8 * 3 * 9,
        P2=32 * 3 * 9,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=32,
    )
    d16 = m.compute(left, right)
    d = d16.astype(np.float32) / 16
    d[d16 < 0] = np.nan
    return d


def test_balanced_beats_opencv_sample_on_cones(data_root):
    s = load_scene("cones", data_root)
    mask = nonoccluded_mask(s.disp_left, s.disp_right)
    opts = {"min_disparity": 0, "num_disparities": 64}
    ours = StereoPipeline(s.rig, rectified=True, options=opts).process(s.left, s.right)
    b_ours = bad_pixel_rate(ours.disparity, s.disp_left, 2.0, mask)["bad"]
    b_base = bad_pixel_rate(_sample_baseline(s.left, s.right, 64), s.disp_left, 2.0, mask)["bad"]
    assert b_ours <= 0.7 * b_base


def test_motorcycle_depth_from_real_calib_within_2_percent(data_root):
    s = load_scene("motorcycle", data_root)
    frame = StereoPipeline(s.rig, rectified=True, options={"near": 2.0, "far": 20.0}).process(
        s.left, s.right
    )
    good = s.nocc_left & (np.abs(frame.disparity - s.disp_left) <= 2.0)
    assert good.mean() > 0.7
    m = depth_metrics(frame.depth, s.depth_left, mask=good)
    assert m["median_rel"] < 0.02


def test_nonoccluded_mask_matches_the_2014_mask(data_root):
    s = load_scene("motorcycle", data_root)
    ours = nonoccluded_mask(s.disp_left, s.disp_right)
    known = np.isfinite(s.disp_left)
    assert (ours[known] == s.nocc_left[known]).mean() > 0.95


def test_cli_left_grid_depth_of_an_unrectified_rig_matches_the_left_camera(scene, tmp_path):
    rig = _unrectified_rig()
    left, right, z_left = _render_pair(scene, rig)
    rig.save(tmp_path / "rig.yaml")
    cv2.imwrite(str(tmp_path / "l.png"), left)
    cv2.imwrite(str(tmp_path / "r.png"), right)
    argv = ["stereo", "--rig", str(tmp_path / "rig.yaml"), "--left", str(tmp_path / "l.png")]
    argv += ["--right", str(tmp_path / "r.png"), "--near", "0.7", "--far", "6", "--left-grid"]
    assert main([*argv, "--out-depth", str(tmp_path / "z.npy")]) == 0
    z = np.load(tmp_path / "z.npy")
    assert z.shape == z_left.shape
    m = depth_metrics(z, z_left)
    assert m["coverage"] > 0.8 and m["median_rel"] < 0.03


def _chessboard(img):
    """Sub-pixel inner corners (54 x 2) of the 9x6 board, or None."""
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, c = cv2.findChessboardCorners(g, (9, 6), flags=flags)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-3)
    return cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit).reshape(-1, 2)


def test_rectify_aligns_board_corners_of_opencvs_real_stereo_set(data_root):
    # calibrated here with plain OpenCV, so this test checks rectification, not rigkit.calib
    root = data_root / "calib" / "opencv_chessboard_stereo"
    pairs = []
    for lf in sorted(root.glob("left*.jpg")):
        L, R = cv2.imread(str(lf)), cv2.imread(str(root / lf.name.replace("left", "right")))
        cl, cr = _chessboard(L), _chessboard(R)
        if cl is not None and cr is not None:
            pairs.append((L, R, cl, cr))
    assert len(pairs) >= 10
    obj = np.zeros((54, 3), np.float32)
    obj[:, :2] = np.mgrid[0:9, 0:6].T.reshape(-1, 2) * 0.025
    objs, ls, rs = [obj] * len(pairs), [p[2] for p in pairs], [p[3] for p in pairs]
    _, K1, D1, _, _ = cv2.calibrateCamera(objs, ls, (640, 480), None, None)
    _, K2, D2, _, _ = cv2.calibrateCamera(objs, rs, (640, 480), None, None)
    out = cv2.stereoCalibrate(
        objs, ls, rs, K1, D1, K2, D2, (640, 480), flags=cv2.CALIB_FIX_INTRINSIC
    )
    R, t = out[5], out[6].ravel()
    cams = {"left": Camera(640, 480, K1, D1.ravel()), "right": Camera(640, 480, K2, D2.ravel())}
    rig = Rig(cams, {"right": (R, t)}, "left")
    raw = np.concatenate([cl[:, 1] - cr[:, 1] for _, _, cl, cr in pairs])
    cache = RectificationCache()
    dy = []
    for L, Rimg, _, _ in pairs:
        lr, rr, _ = rectify(rig, L, Rimg, cache=cache)
        a, b = _chessboard(lr), _chessboard(rr)
        if a is not None and b is not None:
            dy.append(a[:, 1] - b[:, 1])
    dy = np.abs(np.concatenate(dy))
    assert len(cache.entries) == 1
    assert np.median(np.abs(raw)) > 2.0  # the raw pairs are far from row-aligned
    assert dy.size >= 10 * 54
    assert np.median(dy) < 0.2 and np.percentile(dy, 95) < 0.5
