"""The calibrated ``reproject`` method: geometry against hand-computed shifts, ray-cast ground
truth and the real Middlebury 2014 calibration. Small images, so the whole file runs in seconds
(the first run compiles the numba kernels once and caches them)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rigkit import synthetic as syn
from rigkit.camera import Camera
from rigkit.errors import InputError, RigkitError
from rigkit.evaluate import depth_metrics
from rigkit.fit import FITTERS, _raster_cells, _raster_project
from rigkit.fit._raster_types import Grid, Rays
from rigkit.fit.base import Support
from rigkit.fit.reproject import ReprojectPlan, reproject_depth
from rigkit.rig import Rig


def _cam(w, h, f, dist=()):
    return Camera(w, h, [[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], list(dist))


def _project(depth, rx, ry, fill, params):
    """``project_grid`` on one row of points: (U, V, IZ), 1 x n float32 each."""
    n = depth.shape[1]
    U, V, IZ = (np.empty((1, n), np.float32) for _ in range(3))
    grid = Grid(depth, fill, U, V, IZ, np.zeros((2, n + 1), bool), np.empty(1), np.empty(1))
    _raster_project.project_grid(
        grid, Rays(rx, ry, np.zeros((2, n + 1, 2), np.float32)), params, 0, 1
    )
    return U, V, IZ


def _fit(mono_cam, rs_cam, R, t, rs_depth, **options):
    rig = Rig({"mono": mono_cam, "realsense": rs_cam}, {"realsense": (R, t)}, "mono")
    mono = np.zeros((mono_cam.height, mono_cam.width, 3), np.uint8)
    return FITTERS["reproject"](**options).fit(mono, None, rs_depth, rig)


def test_registered_and_asks_for_a_rig():
    cls = FITTERS["reproject"]
    assert cls.needs_rig is True
    with pytest.raises(RigkitError, match="needs a rig"):
        cls().fit(np.zeros((4, 4, 3), np.uint8), None, np.ones((4, 4), np.float32), None)
    with pytest.raises(InputError, match="unknown option"):
        cls(bogus=1)
    with pytest.raises(InputError, match="max_jump"):
        cls(max_jump=0)


def test_identity_rig_returns_the_input_unchanged():
    cam = _cam(64, 48, 60.0)
    rng = np.random.default_rng(0)
    depth = (1.0 + rng.random((48, 64))).astype(np.float32)
    depth = cv2.GaussianBlur(depth, (0, 0), 3)  # smooth: no cell spans a jump
    depth[10:14, 20:30] = np.nan
    res = _fit(cam, cam, np.eye(3), np.zeros(3), depth)
    known = np.isfinite(depth)
    assert np.array_equal(np.isfinite(res.depth), known)
    # every pixel centre lands on a source pixel centre: exact up to float32 rounding
    np.testing.assert_allclose(res.depth[known], depth[known], rtol=1e-6)
    assert np.all(res.support[known] == Support.OBSERVED)
    assert np.all(res.support[~known] == Support.UNKNOWN)


def test_pure_x_baseline_shifts_by_the_hand_computed_disparity_and_leaves_the_gap_occluded():
    # RealSense 47.5 mm to the right of the mono camera, same intrinsics (f = 100 px):
    # a point at depth Z moves by d = f B / Z to the right: 2.25 px at the far plane, 4.75 px at
    # the near one. Left half far, right half near: the near half moves away, opening a gap.
    f, B, w, h, edge = 100.0, 0.0475, 40, 12, 20
    z_far, z_near = f * B / 2.25, f * B / 4.75
    cam = _cam(w, h, f)
    depth = np.full((h, w), z_far, np.float32)
    depth[:, edge:] = z_near
    res = _fit(cam, cam, np.eye(3), np.array([-B, 0.0, 0.0]), depth)
    # each source pixel u covers [u - 0.5, u + 0.5] + d in the mono image; nearest wins
    expect = np.full(w, np.nan, np.float32)
    for x in range(w):
        if -0.5 <= x - 2.25 <= edge - 0.5:
            expect[x] = z_far
        if edge - 0.5 <= x - 4.75 <= w - 0.5:
            expect[x] = z_near
    for row in range(h):
        np.testing.assert_allclose(res.depth[row], expect, rtol=1e-5)
    gap = np.arange(edge + 2, edge + 5)  # columns 22..24 see what the RealSense could not
    assert np.all(np.isnan(res.depth[:, gap]))
    assert np.all(res.support[:, gap] == Support.OCCLUDED)
    assert np.all(res.support[:, :2] == Support.OUTSIDE)  # left of the RealSense's view


def _box_scene():
    wall = syn.plane([0, 0, 3.0], np.eye(3), 6.0, 4.0)
    return [wall, *syn.box([0.05, 0.0, 1.2], [0.3, 0.25, 0.2])]


def test_occluding_box_never_bridges_and_matches_the_ray_cast_truth():
    rig = syn.example_rig(mono_size=(240, 180), rs_size=(160, 120), baseline=0.06, angle_deg=2.0)
    scene = _box_scene()
    _, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    _, gt = syn.render(scene, rig["mono"])
    res = FITTERS["reproject"]().fit(np.zeros((180, 240, 3), np.uint8), None, rs_depth, rig)
    m = depth_metrics(res.depth, gt)
    assert m["median_abs"] < 1e-3
    have = np.isfinite(res.depth) & np.isfinite(gt)
    rel = np.abs(res.depth - gt) / gt
    # away from the silhouette (where either side is within half a RealSense pixel), every
    # pixel is right; nowhere is there a value between the box (~1.1 m) and the wall (3 m)
    g = np.where(np.isfinite(gt), gt, 0).astype(np.float32)
    edge = cv2.dilate(g, np.ones((3, 3))) > 1.05 * cv2.erode(g, np.ones((3, 3)))
    near_edge = cv2.dilate(edge.astype(np.uint8), np.ones((5, 5))) > 0
    assert np.all(rel[have & ~near_edge] < 0.01)
    blend = have & (res.depth > 1.5) & (res.depth < 2.9)
    assert not np.any(blend)
    # the box hides some wall from the RealSense but not from the mono camera
    assert np.count_nonzero(res.support == Support.OCCLUDED) > 20
    assert np.all(np.isnan(res.depth[res.support == Support.OCCLUDED]))


FULL_DIST = [-0.2, 0.09, 0.001, -0.0015, -0.01, 0.02, 0.01, 0.003, 0.001, -0.001, 0.0005, 0.0008]


def test_full_opencv_distortion_model_matches_projectpoints():
    K = np.array([[800.0, 0.5, 320.0], [0, 790.0, 240.0], [0, 0, 1]])
    dist = np.array([*FULL_DIST, 0.01, -0.02])  # 14 coefficients incl. tilt
    rng = np.random.default_rng(1)
    P3 = np.column_stack([rng.uniform(-0.5, 0.5, (50, 2)), rng.uniform(1, 3, 50)])
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.015]))[0]
    t = np.array([0.05, -0.01, 0.02])
    ref, _ = cv2.projectPoints(P3, cv2.Rodrigues(R)[0], t, K, dist)
    ref = ref.reshape(-1, 2)
    ref[:, 0] += K[0, 1] * (ref[:, 1] - K[1, 2]) / K[1, 1]  # OpenCV ignores skew; we do not
    params = _raster_project.pack(K, dist, R, t, np.inf)
    rx = np.ascontiguousarray((P3[:, 0] / P3[:, 2]).reshape(1, -1), dtype=np.float32)
    ry = np.ascontiguousarray((P3[:, 1] / P3[:, 2]).reshape(1, -1), dtype=np.float32)
    depth = P3[:, 2].reshape(1, -1).astype(np.float32)
    U, V, IZ = _project(depth, rx, ry, depth, params)
    np.testing.assert_allclose(np.column_stack([U[0], V[0]]), ref, atol=2e-3)
    np.testing.assert_allclose(1 / IZ[0], (P3 @ R.T + t)[:, 2], rtol=1e-5)


def test_distortion_on_both_sides_matches_the_ray_cast_truth():
    rs_dist = [0.08, -0.05, 0.0005, 0.0003, 0.0]
    mono_dist = FULL_DIST[:8]  # rational model
    rig = syn.example_rig(
        mono_size=(240, 180), rs_size=(160, 120), angle_deg=2.0, mono_dist=mono_dist,
        rs_dist=rs_dist,
    )  # fmt: skip
    scene = syn.default_scene()
    _, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    _, gt = syn.render(scene, rig["mono"])
    res = FITTERS["reproject"]().fit(np.zeros((180, 240, 3), np.uint8), None, rs_depth, rig)
    m = depth_metrics(res.depth, gt)
    assert m["median_abs"] < 1e-3
    assert m["median_rel"] < 5e-4
    # ignoring either lens model would shift the corners by pixels: check the corners too
    corner = np.zeros(gt.shape, bool)
    corner[:45, :60] = corner[-45:, -60:] = True
    mc = depth_metrics(res.depth, gt, mask=corner)
    assert mc["median_rel"] < 1e-3
    # the barrel mono lens sees more than the RealSense: the rest is outside or occluded
    assert m["coverage"] > 0.7
    empty = np.isnan(res.depth) & np.isfinite(gt)
    outside_or_occluded = np.isin(res.support, [Support.OUTSIDE, Support.OCCLUDED])
    assert np.mean(outside_or_occluded[empty]) > 0.95


def test_target_smaller_than_source_works_and_stays_accurate():
    rig = syn.example_rig(mono_size=(96, 72), rs_size=(320, 240), angle_deg=2.0)
    scene = syn.default_scene()
    _, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    _, gt = syn.render(scene, rig["mono"])
    res = FITTERS["reproject"]().fit(np.zeros((72, 96, 3), np.uint8), None, rs_depth, rig)
    assert res.depth.shape == (72, 96) and res.depth.dtype == np.float32
    m = depth_metrics(res.depth, gt)
    assert m["median_rel"] < 1e-3
    assert m["coverage"] > 0.9


def test_denser_target_has_no_salt_holes():
    rig = syn.example_rig(mono_size=(480, 360), rs_size=(120, 90), angle_deg=2.0)
    scene = [syn.plane([0, 0, 2.0], np.eye(3), 8.0, 6.0)]
    _, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    res = FITTERS["reproject"]().fit(np.zeros((360, 480, 3), np.uint8), None, rs_depth, rig)
    empty = np.isnan(res.depth).astype(np.uint8)
    n, labels = cv2.connectedComponents(empty, connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    enclosed = [k for k in range(1, n) if k not in border]
    assert enclosed == []  # every empty pixel is outside the view, none inside the plane
    assert np.mean(empty) < 0.1
    assert np.count_nonzero(res.support == Support.OUTSIDE) == np.count_nonzero(empty)


def test_free_function_agrees_with_the_fitter_and_threads_do_not_change_the_result():
    rig = syn.example_rig(mono_size=(200, 150), rs_size=(160, 120), angle_deg=2.0)
    scene = syn.default_scene()
    _, rs_depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    T = rig.transform("realsense", "mono")
    d1, s1, c1 = reproject_depth(rs_depth, ReprojectPlan(rig["realsense"], rig["mono"], T))
    d3, s3, _ = reproject_depth(
        rs_depth, ReprojectPlan(rig["realsense"], rig["mono"], T, threads=3)
    )
    np.testing.assert_array_equal(d1, d3)
    np.testing.assert_array_equal(s1, s3)
    assert c1["observed"] == np.count_nonzero(s1 == Support.OBSERVED)
    assert sum(c1.values()) == d1.size
    with pytest.raises(InputError, match="depth"):
        reproject_depth(rs_depth[:-1], ReprojectPlan(rig["realsense"], rig["mono"], T))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_support_codes_do_not_depend_on_the_thread_count_at_band_edges(seed):
    # A rotated rig and sparse depth: the field-of-view polygon's slanted edges cross the
    # boundaries of the bands of target rows that threads share. Filled band by band (until
    # issue 12, round 4), it left some boundary pixels OUTSIDE that one band marked UNKNOWN.
    rng = np.random.default_rng(seed)
    src, dst = _cam(48, 36, 40.0), _cam(360, 225, 200.0)
    R = cv2.Rodrigues(np.deg2rad(rng.uniform(-8, 8, 3)))[0]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), 0.0]
    depth = (2.0 + rng.uniform(0, 0.3, (36, 48))).astype(np.float32)
    depth[rng.random((36, 48)) < 0.6] = np.nan
    d1, s1, c1 = reproject_depth(depth, ReprojectPlan(src, dst, T, threads=1))
    assert c1["unknown"] > 1000 and c1["outside"] > 1000  # the polygon's edges are in view
    for threads in (2, 3):
        d, s, c = reproject_depth(depth, ReprojectPlan(src, dst, T, threads=threads))
        np.testing.assert_array_equal(d, d1)
        np.testing.assert_array_equal(s, s1)
        assert c == c1


def test_middlebury_motorcycle_view1_depth_transfers_into_view0(data_root):
    """Real calibration (calib.txt: K0, K1 with doffs, 193 mm baseline). Measured: coverage
    99.90 % of view 0's non-occluded pixels, median relative error 0.016 % (0.48 mm), 0.48 %
    of the covered pixels more than 1 % off."""
    from rigkit.datasets import load_scene

    sc = load_scene("motorcycle", data_root)
    rig = sc.rig.pair(mono="left", realsense="right")
    res = FITTERS["reproject"]().fit(sc.left, sc.right, sc.depth_right, rig)
    m = depth_metrics(res.depth, sc.depth_left, mask=sc.nocc_left)
    assert m["coverage"] > 0.995
    assert m["median_rel"] < 5e-4
    assert m["median_abs"] < 1.5e-3
    assert m["good_rate"] > 0.99  # within 5 %, missing counted as not good
    # what view 0 sees but view 1 does not is mostly marked occluded, not given depth
    occluded = ~sc.nocc_left & np.isfinite(sc.depth_left)
    assert np.mean(np.isnan(res.depth[occluded])) > 0.5


@pytest.mark.parametrize(
    "dist",
    [
        [],  # pinhole
        [-0.12, 0.08, 0.0008, -0.0006, -0.02],  # Brown-Conrady
        FULL_DIST[:8],  # rational
        [*FULL_DIST, 0.01, -0.02],  # thin prism and tilt
    ],
    ids=["pinhole", "brown", "rational", "tilt"],
)
def test_each_lens_loop_of_the_grid_projection_matches_projectpoints(dist):
    # project_grid runs one vectorised loop per lens model: each must agree with OpenCV, place
    # unknown pixels through their stand-in depth, and leave them out of 1/z
    K = np.array([[800.0, 0.0, 320.0], [0, 790.0, 240.0], [0, 0, 1]])
    rng = np.random.default_rng(2)
    P3 = np.column_stack([rng.uniform(-0.5, 0.5, (37, 2)), rng.uniform(1, 3, 37)])
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.015]))[0]
    t = np.array([0.05, -0.01, 0.02])
    ref, _ = cv2.projectPoints(P3, cv2.Rodrigues(R)[0], t, K, np.array(dist, float))
    rx = (P3[:, 0] / P3[:, 2]).reshape(1, -1).astype(np.float32)
    ry = (P3[:, 1] / P3[:, 2]).reshape(1, -1).astype(np.float32)
    stand_in = P3[:, 2].reshape(1, -1).astype(np.float32)
    depth = stand_in.copy()
    depth[0, ::3] = np.nan  # unknown: placed through the stand-in, 1/z = 0
    params = _raster_project.pack(K, np.array(dist, float), R, t, np.inf)
    U, V, IZ = _project(depth, rx, ry, stand_in, params)
    np.testing.assert_allclose(np.column_stack([U[0], V[0]]), ref.reshape(-1, 2), atol=2e-3)
    known = np.isfinite(depth[0])
    np.testing.assert_allclose(1 / IZ[0, known], (P3[known] @ R.T + t)[:, 2], rtol=1e-5)
    assert np.all(IZ[0, ~known] == 0)


def test_row_stand_in_and_row_span_follow_their_definitions():
    nan = np.nan
    depth = np.array(
        [[nan, nan, 2.0, nan, 3.0, nan], [nan] * 6, [1.0, nan, nan, nan, nan, 4.0]], np.float32
    )
    out = np.empty_like(depth)
    _raster_project.row_fill(depth, np.float32(7.0), out, 0, 3)
    expect = [[2, 2, 2, 3, 3, 3], [7] * 6, [1, 4, 4, 4, 4, 4]]  # the farther of left and right
    np.testing.assert_array_equal(out, np.array(expect, np.float32))
    V = np.array([[nan, 5.0, -1.5, 2.0, nan, 9.25], [nan] * 6, [3.0] * 6], np.float32)
    lo, hi = np.empty(3), np.empty(3)
    _raster_project.row_span(V, lo, hi, 0, 3)
    np.testing.assert_array_equal(lo, [-1.5, np.inf, 3.0])
    np.testing.assert_array_equal(hi, [9.25, -np.inf, 3.0])


def test_row_stand_in_word_by_word_matches_a_plain_scan():
    # _fill_row skips whole words of 8 known or 8 unknown pixels: rows of long known runs,
    # long holes, mixed words and widths that are not whole words (the rest pixel by pixel)
    rng = np.random.default_rng(5)
    for w in (8, 13, 37, 64, 203):
        runs = np.repeat(rng.random(w // 3 + 1) < 0.5, rng.integers(1, 20, w // 3 + 1))[:w]
        known = np.resize(runs, (6, w)) & (rng.random((6, w)) < 0.97)
        known[1] = False  # an empty row takes the fallback
        known[2] = True
        depth = np.where(known, 0.5 + rng.random((6, w)), np.nan).astype(np.float32)
        out = np.empty_like(depth)
        _raster_project.row_fill(depth, np.float32(7.0), out, 0, 6)
        for i, row in enumerate(depth):
            idx = np.flatnonzero(row > 0)
            if idx.size == 0:
                np.testing.assert_array_equal(out[i], 7.0)
                continue
            j = np.arange(w)
            left = row[idx[np.clip(np.searchsorted(idx, j, "right") - 1, 0, None)]]
            right = row[idx[np.clip(np.searchsorted(idx, j, "left"), None, idx.size - 1)]]
            np.testing.assert_array_equal(out[i], np.maximum(left, right), err_msg=f"w={w}")


@pytest.mark.parametrize(
    ("mono_size", "K"),
    # the last: 6x the source's density, cells of 6 pixels a side: no cell fits K = 4, so
    # whole runs skip the vector pass (``_raster_cells._none_fit``)
    [((150, 112), 2), ((240, 180), 3), ((330, 248), 4), ((600, 450), 4)],
)
def test_vectorised_cell_rows_match_the_scalar_float64_path(mono_size, K):
    # The fast path rasterises full cells a cell row at a time in float32 lanes; the scalar
    # path draws each cell in float64. Same pixels, same depth to float32 rounding, same
    # support, on a scene with slanted planes, a sphere, noise, holes, occluding edges and
    # distortion on both sides.
    rig = syn.example_rig(
        mono_size=mono_size, rs_size=(100, 75), angle_deg=2.0,
        mono_dist=[-0.12, 0.08, 0.0008, -0.0006, -0.02], rs_dist=[0.05, -0.02, 0, 0],
    )  # fmt: skip
    rs, mono = rig["realsense"], rig["mono"]
    assert _raster_cells.cells_per_side(mono.fx / rs.fx) == K
    _, rs_depth = syn.render(syn.default_scene(), rs, *rig.poses["realsense"])
    rs_depth = syn.degrade_depth(rs_depth, seed=3, sigma_at_1m=0.002, quantum=1e-3)
    T = rig.transform("realsense", "mono")
    fast, s_fast, _ = reproject_depth(rs_depth, ReprojectPlan(rs, mono, T, threads=2))
    ref, s_ref, _ = reproject_depth(rs_depth, ReprojectPlan(rs, mono, T, threads=2, reference=True))
    same = np.isfinite(fast) == np.isfinite(ref)
    assert np.count_nonzero(~same) <= 2  # a pixel exactly on a surface's outline may flip
    both = np.isfinite(fast) & np.isfinite(ref)
    assert both.sum() > 0.5 * fast.size
    np.testing.assert_allclose(fast[both], ref[both], rtol=2e-6)
    assert np.count_nonzero(s_fast != s_ref) <= 2


def _longest_run(mask: np.ndarray) -> int:
    """Longest horizontal run of True in a 2-D bool mask."""
    edges = np.diff(np.pad(mask.astype(np.int8), ((0, 0), (1, 1))), axis=1)
    starts, stops = np.nonzero(edges == 1), np.nonzero(edges == -1)
    return int((stops[1] - starts[1]).max()) if starts[1].size else 0


def test_real_sparse_depth_into_the_colour_camera_marks_no_occlusion_streaks(data_root):
    # The shared D435 recording: depth camera (fx 390) into its own colour camera (fx 613),
    # 14.3 mm away, as the real frame and with random holes added to 75 % (sparse, like
    # textureless scenes). A real occlusion strip is at most f B / z_min wide (about 26 px
    # here); rows of stand-in depths once drew OCCLUDED streaks of 58 px on the real frame and
    # 158 px on the sparse one (issue 12). The colour camera sees less than the depth camera:
    # nothing is OUTSIDE, and every empty pixel is UNKNOWN or in a bounded occlusion strip.
    from rigkit.io.realsense import Recording

    rec = Recording(data_root / "realsense" / "single_depth_color_640x480.bag")
    rig = rec.rig()
    src, dst = rig["realsense_depth"], rig["realsense"]
    T = rig.transform("realsense_depth", "realsense")
    depth = next(iter(rec.frames(color=False))).depth
    holes = syn.degrade_depth(
        np.nan_to_num(depth, nan=1.0), seed=2, sigma_at_1m=0, quantum=0, edge_px=0,
        blob_fraction=0.75,
    )  # fmt: skip
    sparse = np.where(np.isnan(holes), np.float32(np.nan), depth)
    assert np.isnan(sparse).mean() > 0.7
    bound = dst.fx * np.linalg.norm(T[:3, 3]) / np.nanmin(depth) + dst.fx / src.fx + 1
    for d in (depth, sparse):
        z, support, counts = reproject_depth(d, ReprojectPlan(src, dst, T, threads=2))
        assert _longest_run(support == Support.OCCLUDED) <= bound
        assert counts["outside"] == 0
        assert counts["occluded"] < 0.02 * z.size
        assert counts["unknown"] + counts["occluded"] == np.count_nonzero(np.isnan(z))


@pytest.mark.parametrize(("baseline", "angle"), [(0.06, 2.0), (-0.06, 0.0), (0.15, 2.0)])
def test_occlusion_behind_a_realsense_edge_hole_is_flagged_and_only_there(baseline, angle):
    # Exact ground truth: a mono pixel is truly hidden when its surface point, seen from the
    # RealSense, lies behind what the RealSense sees there. The RealSense depth has the
    # D415's hole band on the far side of every edge (3 px): that far surface was visible
    # but not measured, so it must come out UNKNOWN, while what the near box truly hides
    # must come out OCCLUDED, on whichever side the mono camera sits.
    rig = syn.example_rig(
        mono_size=(240, 180), rs_size=(160, 120), baseline=baseline, angle_deg=angle
    )
    rs, mono = rig["realsense"], rig["mono"]
    scene = _box_scene()
    _, clean = syn.render(scene, rs, *rig.poses["realsense"])
    src = syn.degrade_depth(clean, seed=0, sigma_at_1m=0, quantum=0, blob_fraction=0, edge_px=3)
    assert np.isnan(src).sum() > np.isnan(clean).sum() + 200  # the hole band is there
    _, gt = syn.render(scene, mono)
    T = rig.transform("realsense", "mono")
    z, support, _ = reproject_depth(src, ReprojectPlan(rs, mono, T))
    P = np.column_stack([mono.pixel_rays().reshape(-1, 2) * gt.reshape(-1, 1), gt.reshape(-1)])
    Ti = np.linalg.inv(T)
    Q = P @ Ti[:3, :3].T + Ti[:3, 3]
    uv = np.round(rs.project(Q)).astype(int)
    inb = (uv[:, 0] >= 0) & (uv[:, 0] < rs.width) & (uv[:, 1] >= 0) & (uv[:, 1] < rs.height)
    seen = np.full(len(Q), np.nan)
    seen[inb] = clean[uv[inb, 1], uv[inb, 0]]
    hidden = (seen < Q[:, 2] * 0.99).reshape(gt.shape)
    occluded, empty = support == Support.OCCLUDED, np.isnan(z)
    assert np.count_nonzero(hidden & empty) > 100
    assert np.all(occluded[hidden & empty])  # every truly hidden empty pixel
    assert not np.any((support == Support.UNKNOWN) & hidden)
    # and OCCLUDED only there: within one RealSense pixel (rounded up, plus one) of it
    r = int(np.ceil(mono.fx / rs.fx)) + 1
    near = cv2.dilate(hidden.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)) > 0
    assert np.all(near[occluded])
    assert np.count_nonzero(occluded & hidden) > 0.8 * np.count_nonzero(occluded)
