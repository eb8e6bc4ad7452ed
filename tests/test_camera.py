"""Camera: projection round trips (with distortion), scaling, and input checks."""

import numpy as np
import pytest

from rigkit import Camera, InputError

K = [[800.0, 0, 639.5], [0, 790.0, 479.5], [0, 0, 1]]
DIST = [-0.2, 0.05, 0.001, -0.0008, -0.01]


def random_points(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(-1.2, 1.2, n), rng.uniform(-0.9, 0.9, n), rng.uniform(1.0, 6.0, n)]
    )


@pytest.mark.parametrize("dist", [[], DIST, DIST + [0.01, 0.0, 0.0]])
def test_project_then_backproject_returns_the_points(dist):
    cam = Camera(1280, 960, K, dist)
    P = random_points()
    px = cam.project(P)
    back = cam.backproject(px, P[:, 2])
    np.testing.assert_allclose(back, P, atol=1e-7)


def test_backproject_then_project_returns_the_pixels_with_distortion():
    cam = Camera(1280, 960, K, DIST)
    rng = np.random.default_rng(1)
    px = np.column_stack([rng.uniform(0, 1279, 300), rng.uniform(0, 959, 300)])
    P = cam.backproject(px, rng.uniform(0.5, 5, 300))
    np.testing.assert_allclose(cam.project(P), px, atol=1e-6)


def test_project_matches_the_pinhole_formula_without_distortion():
    cam = Camera(1280, 960, K)
    px = cam.project([[0.5, -0.25, 2.0]])
    np.testing.assert_allclose(px, [[800 * 0.25 + 639.5, 790 * -0.125 + 479.5]], atol=1e-12)


def test_points_behind_the_camera_project_to_nan():
    cam = Camera(640, 480, K)
    px = cam.project([[0, 0, -1.0], [0, 0, 1.0]])
    assert np.all(np.isnan(px[0])) and np.all(np.isfinite(px[1]))


def test_scaled_keeps_the_lens_pixel_centres_map_by_half_pixel_rule():
    cam = Camera(1280, 960, K, DIST)
    half = cam.scaled(640, 480)
    P = random_points()
    full_px = cam.project(P)
    half_px = half.project(P)
    # a pixel centre u at full size sits at (u + 0.5) * s - 0.5 at scale s
    np.testing.assert_allclose(half_px, (full_px + 0.5) * 0.5 - 0.5, atol=1e-9)
    assert half.size == (640, 480)
    np.testing.assert_array_equal(half.dist, cam.dist)
    # and scaling back gives the original camera
    back = half.scaled(1280, 960)
    np.testing.assert_allclose(back.K, cam.K, atol=1e-12)


def test_undistort_points_gives_normalised_coordinates():
    cam = Camera(1280, 960, K, DIST)
    P = random_points(50)
    n = cam.undistort_points(cam.project(P))
    np.testing.assert_allclose(n, P[:, :2] / P[:, 2:], atol=1e-9)


def test_pixel_rays_cover_the_image_grid():
    cam = Camera(8, 6, [[10, 0, 3.5], [0, 10, 2.5], [0, 0, 1]])
    rays = cam.pixel_rays()
    assert rays.shape == (6, 8, 2)
    np.testing.assert_allclose(rays[0, 0], [-0.35, -0.25])


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(width=0, height=480, K=K), "width"),
        (dict(width=640, height=-1, K=K), "height"),
        (dict(width=640, height=480, K=np.eye(2)), "K"),
        (dict(width=640, height=480, K=[[0, 0, 1], [0, 1, 1], [0, 0, 1]]), "fx"),
        (dict(width=640, height=480, K=K, dist=[0.1, 0.2, 0.3]), "dist"),
        (dict(width=640, height=480, K=[[500, 0.5, 320], [0, 500, 240], [0, 0, 1]]), "skew"),
    ],
)
def test_invalid_camera_raises_value_error_naming_the_field(kwargs, word):
    with pytest.raises(InputError, match=word):
        Camera(**kwargs)


def test_project_rejects_wrong_shape_naming_points():
    with pytest.raises(ValueError, match="points"):
        Camera(640, 480, K).project(np.zeros((4, 2)))
