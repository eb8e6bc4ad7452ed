"""rigkit.synthetic: ray-cast depth is exact, colour lands where Camera.project says, and the
RealSense-like degradation has the statistics it promises."""

import numpy as np
import pytest

from rigkit import Camera
from rigkit import synthetic as syn

CAM = Camera(160, 120, [[150, 0, 79.5], [0, 150, 59.5], [0, 0, 1]])


def test_fronto_parallel_plane_renders_its_exact_depth():
    scene = [syn.plane([0, 0, 2.5], np.eye(3), 10, 10, seed=1)]
    bgr, depth = syn.render(scene, CAM)
    assert bgr.shape == (120, 160, 3) and bgr.dtype == np.uint8
    np.testing.assert_allclose(depth, 2.5, atol=1e-6)


def test_tilted_plane_depth_matches_the_plane_equation_under_distortion():
    cam = Camera(160, 120, CAM.K, [-0.25, 0.08, 0.001, 0.0005, 0.0])
    R, _ = syn.look_at([0, 0, 0], [0.4, 0, 1])  # plane normal tilted by ~22 degrees
    n = R[2]
    scene = [syn.plane(2.0 * n, R.T, 20, 20, seed=2)]
    _, depth = syn.render(scene, cam)
    v, u = np.mgrid[0:120, 0:160]
    rays = cam.undistort_points(np.column_stack([u.ravel(), v.ravel()]))
    d = np.column_stack([rays, np.ones(len(rays))])
    expected = 2.0 / (d @ n)  # points X = z * d on the plane n.X = 2
    np.testing.assert_allclose(depth.ravel(), expected, rtol=1e-6)  # float32 output


def test_a_small_bright_patch_lands_where_camera_project_puts_it():
    tex = np.zeros((8, 8, 3), np.uint8)
    wall = syn.Quad(np.array([-5, -5, 3.0]), np.array([10, 0, 0.0]), np.array([0, 10, 0.0]), tex)
    white = np.full((4, 4, 3), 255, np.uint8)
    X = np.array([0.31, -0.17, 2.0])  # the patch centre, in front of the wall
    patch = syn.Quad(X - [0.02, 0.02, 0], np.array([0.04, 0, 0]), np.array([0, 0.04, 0]), white)
    bgr, depth = syn.render([wall, patch], CAM)
    v, u = np.nonzero(bgr[..., 0] > 128)
    expected = CAM.project(X[None])[0]
    assert abs(u.mean() - expected[0]) < 0.5 and abs(v.mean() - expected[1]) < 0.5
    assert np.allclose(depth[v, u], 2.0)


def test_render_at_a_pose_sees_the_scene_from_that_camera():
    rig = syn.example_rig(mono_size=(160, 120), rs_size=(160, 120), angle_deg=3.0)
    X = np.array([0.2, 0.1, 3.0])
    scene = [syn.plane(X, np.eye(3), 0.02, 0.02, texture=np.full((2, 2, 3), 255, np.uint8))]
    T = rig.pose("realsense")
    bgr, depth = syn.render(scene, rig["realsense"], T[:3, :3], T[:3, 3])
    Xc = T[:3, :3] @ X + T[:3, 3]
    u, v = rig["realsense"].project(Xc[None])[0]
    assert depth[round(v), round(u)] == pytest.approx(Xc[2], abs=1e-3)


def test_sphere_depth_is_the_nearest_surface():
    scene = [syn.Sphere(np.array([0, 0, 2.0]), 0.5, syn.noise_texture(32, 64))]
    _, depth = syn.render(scene, CAM)
    assert depth[60, 80] == pytest.approx(1.5, abs=2e-3)  # pixel 79.5 is half a pixel off centre
    assert np.isnan(depth[0, 0])


def test_supersampling_changes_colour_only():
    scene = syn.default_scene()
    a, da = syn.render(scene, CAM)
    b, db = syn.render(scene, CAM, supersample=2)
    np.testing.assert_array_equal(da, db)
    assert np.abs(a.astype(int) - b).mean() > 0.1


def test_degradation_noise_grows_as_z_squared_and_is_quantised():
    z = np.full((200, 200), 1.0, np.float32)
    z[:, 100:] = 3.0
    d = syn.degrade_depth(z, seed=3, edge_px=0, blob_fraction=0.0)
    near, far = d[:, :100], d[:, 100:]
    assert np.nanstd(near) == pytest.approx(0.0024, rel=0.1)
    assert np.nanstd(far) == pytest.approx(0.0024 * 9, rel=0.1)
    np.testing.assert_allclose(d[np.isfinite(d)] * 1000 % 1, 0, atol=2e-3)


def test_degradation_punches_holes_beside_occluding_edges_and_blobs():
    z = np.full((100, 100), 4.0, np.float32)
    z[30:70, 30:70] = 1.0  # a near box
    d = syn.degrade_depth(z, seed=1, edge_px=3, blob_fraction=0.0, sigma_at_1m=0.0)
    assert np.all(np.isnan(d[50, 27:30])) and np.all(np.isfinite(d[50, 30:70]))
    assert np.isfinite(d[50, 20])
    blobs = syn.degrade_depth(np.full((200, 200), 2.0, np.float32), blob_fraction=0.05)
    assert 0.05 <= np.isnan(blobs).mean() < 0.12


def test_add_outliers_replaces_the_share_of_known_pixels_within_the_range():
    depth = np.full((40, 50), 2.0, np.float32)
    depth[:10] = np.nan
    got = syn.add_outliers(depth, 0.02, 20.0, 80.0, seed=1)
    changed = got != 2.0
    assert np.isnan(got[:10]).all() and depth[10, 0] == 2.0  # holes stay, input untouched
    assert changed[10:].sum() == round(0.02 * 40 * 50 * 3 / 4)
    assert (got[10:][changed[10:]] >= 20.0).all() and (got[10:][changed[10:]] <= 80.0).all()
    assert np.array_equal(got, syn.add_outliers(depth, 0.02, 20.0, 80.0, seed=1), equal_nan=True)
    with pytest.raises(ValueError, match="share"):
        syn.add_outliers(depth, 2.0, 1.0, 2.0)
    with pytest.raises(ValueError, match="near"):
        syn.add_outliers(depth, 0.02, 0.0, 2.0)
