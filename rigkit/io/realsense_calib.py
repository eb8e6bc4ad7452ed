"""librealsense intrinsics and extrinsics into rigkit's Camera and Rig (pure numpy, no device).

librealsense describes a stream by ``rs2_intrinsics`` (width, height, ppx, ppy, fx, fy, a lens
model and five coefficients) and a pair of streams by ``rs2_extrinsics`` (a **column-major** 3x3
rotation and a translation in metres, mapping points of the first stream into the second:
``p_to = R @ p_from + t``). Pixel centres sit at integer coordinates in both libraries, so K is
``[[fx, 0, ppx], [0, fy, ppy], [0, 0, 1]]`` unchanged.

Lens models (checked against pyrealsense2 2.59's own rs2_project / rs2_deproject):
  none, brown_conrady     OpenCV's [k1, k2, p1, p2, k3] exactly: copied bit for bit.
  inverse_brown_conrady   the colour camera of most D400s. Despite the name, 2.59 deprojects
                          by iteratively inverting the FORWARD polynomial, exactly as OpenCV's
                          undistortPoints does (agreement 2e-5 in normalised units), and
                          projects with the modified formula below (0.01 px from OpenCV at
                          D455 magnitudes). So the coefficients are copied as OpenCV's. Upstream
                          itself is unsure what the firmware means (librealsense PR #13833,
                          "D400 color intrinsics are Brown Conrady, not inverse", left unmerged).
  modified_brown_conrady  tangential terms act on the radially distorted point; identical to
                          OpenCV when p1 = p2 = 0, otherwise fitted: the least-squares OpenCV
                          [k1, k2, p1, p2, k3] over a grid spanning the image (the model is
                          linear in them), with the largest residual in pixels kept beside the
                          camera in the rig file (``rs_fit_error_px``).
  kannala_brandt4, ftheta  fisheye (T265): refused, rigkit's Camera has no fisheye model.
The original model and coefficients always stay beside the camera (``rs_model``, ``rs_coeffs``).
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..errors import RigkitError

COPIED_MODELS = ("none", "brown_conrady", "inverse_brown_conrady")
FITTED_MODELS = ("modified_brown_conrady",)


def camera_from_intrinsics(
    width: int, height: int, fx: float, fy: float, ppx: float, ppy: float, model: str, coeffs
) -> tuple[Camera, dict]:
    """A Camera from librealsense intrinsics, and the provenance to keep in the rig file.

    model: the lens model's name as librealsense spells it ("brown_conrady", ...); coeffs: its
    five coefficients. Returns (camera, meta) where meta holds ``rs_model``, ``rs_coeffs`` and,
    for fitted models, ``rs_fit_error_px`` (largest residual of the OpenCV fit, pixels).
    """
    K = np.array([[fx, 0.0, ppx], [0.0, fy, ppy], [0.0, 0.0, 1.0]], dtype=np.float64)
    c = np.asarray(coeffs, dtype=np.float64).ravel()
    if c.size != 5:
        raise RigkitError(f"librealsense intrinsics need 5 distortion coefficients, got {c.size}")
    meta = {"rs_model": model, "rs_coeffs": [float(v) for v in c]}
    if model == "none" or not np.any(c):
        return Camera(width, height, K, []), meta
    if model in COPIED_MODELS or (model == "modified_brown_conrady" and not np.any(c[2:4])):
        return Camera(width, height, K, c.copy()), meta
    if model not in FITTED_MODELS:
        raise RigkitError(
            f"the {model} lens model (a fisheye) cannot be represented by rigkit's camera model"
        )
    dist, err = _fit_opencv(width, height, K, model, c)
    meta["rs_fit_error_px"] = float(err)
    return Camera(width, height, K, dist), meta


def pose_from_extrinsics(rotation, translation) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) from librealsense extrinsics: ``rotation`` is 9 numbers, **column-major**.

    Returns R (3x3 float64, projected onto the nearest rotation: librealsense stores float32,
    whose rounding can exceed the rig file's 1e-6 orthonormality check) and t (3,) metres.
    """
    r = np.asarray(rotation, dtype=np.float64).ravel()
    t = np.asarray(translation, dtype=np.float64).ravel()
    if r.size != 9 or t.size != 3:
        raise RigkitError("librealsense extrinsics need 9 rotation and 3 translation values")
    R = r.reshape(3, 3).T  # column-major storage: element (i, j) is r[3 * j + i]
    u, _, vt = np.linalg.svd(R)
    R_near = u @ vt
    if np.linalg.det(R_near) < 0 or np.abs(R_near - R).max() > 1e-3:
        raise RigkitError("the recorded extrinsics rotation is not a rotation matrix")
    return R_near, t


def extrinsics_from_pose(R, t) -> tuple[list[float], list[float]]:
    """The inverse of :func:`pose_from_extrinsics`: (column-major 9-list, 3-list)."""
    R = np.asarray(R, dtype=np.float64)
    return [float(v) for v in R.T.ravel()], [float(v) for v in np.asarray(t).ravel()]


def _brown(x, y, c, tangential_after: bool):
    r2 = x * x + y * y
    f = 1 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2
    xr, yr = x * f, y * f
    if tangential_after:  # modified: tangential terms on the radially distorted point
        x, y = xr, yr
    return (
        xr + 2 * c[2] * x * y + c[3] * (r2 + 2 * x * x),
        yr + 2 * c[3] * x * y + c[2] * (r2 + 2 * y * y),
    )


def _invert(fn, xt, yt, iters: int = 30):
    """Solve fn(x, y) = (xt, yt) pointwise by Newton's method with a numerical Jacobian."""
    x, y = xt.copy(), yt.copy()
    h = 1e-7
    for _ in range(iters):
        fx, fy = fn(x, y)
        ex, ey = fx - xt, fy - yt
        ax, ay = fn(x + h, y)
        bx, by = fn(x, y + h)
        j11, j21 = (ax - fx) / h, (ay - fy) / h
        j12, j22 = (bx - fx) / h, (by - fy) / h
        det = j11 * j22 - j12 * j21
        x = x - (j22 * ex - j12 * ey) / det
        y = y - (-j21 * ex + j11 * ey) / det
    return x, y


def _fit_opencv(width, height, K, model, c, n: int = 41):
    """Least-squares OpenCV [k1, k2, p1, p2, k3] matching librealsense's model on a grid of
    distorted pixels spanning the image; returns (dist, largest residual in pixels)."""
    u, v = np.meshgrid(np.linspace(0, width - 1, n), np.linspace(0, height - 1, n))
    xd = ((u - K[0, 2]) / K[0, 0]).ravel()
    yd = ((v - K[1, 2]) / K[1, 1]).ravel()
    xu, yu = _invert(lambda x, y: _brown(x, y, c, tangential_after=True), xd, yd)
    r2 = xu * xu + yu * yu
    # xd - xu = xu (k1 r2 + k2 r4 + k3 r6) + 2 p1 xu yu + p2 (r2 + 2 xu^2), and likewise for y
    ax = np.stack([xu * r2, xu * r2**2, 2 * xu * yu, r2 + 2 * xu**2, xu * r2**3], axis=1)
    ay = np.stack([yu * r2, yu * r2**2, r2 + 2 * yu**2, 2 * xu * yu, yu * r2**3], axis=1)
    A = np.concatenate([ax * K[0, 0], ay * K[1, 1]])  # residuals in pixels
    b = np.concatenate([(xd - xu) * K[0, 0], (yd - yu) * K[1, 1]])
    k, *_ = np.linalg.lstsq(A, b, rcond=None)
    err = np.abs(A @ k - b).max()
    return k, err
