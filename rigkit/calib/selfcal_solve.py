"""The numerics of self-calibration: mono pixels against RealSense 3-D points.

A model maps a point X (metres, RealSense colour frame) into the mono image: X_mono = R X + t,
then OpenCV's pinhole + distortion projection with K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
and dist = (k1, k2, p1, p2, k3). Parameters live in one vector

    x = (rvec 3, tvec 3, fx, fy, cx, cy, k1, k2, p1, p2, k3)

of which a boolean mask ``free`` says which are solved for; the rest stay at their values.
Residuals are pixel errors divided by each point's standard deviation, and their Jacobian comes
from ``cv2.projectPoints`` (analytic, so a refit of a few thousand points costs milliseconds).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares

NAMES = ("rx", "ry", "rz", "tx", "ty", "tz", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
POSE = np.array([True] * 6 + [False] * 9)
INTRINSICS = ("fx", "fy", "cx", "cy", "k1", "k2")  # solved for whenever the data determine them


def pack(R: np.ndarray, t: np.ndarray, K: np.ndarray, dist) -> np.ndarray:
    """The parameter vector (15,) of pose (R 3x3, t (3,) metres: RealSense -> mono), K and
    distortion (any OpenCV length; only the first five are kept)."""
    d = np.zeros(5)
    dist = np.asarray(dist, np.float64).ravel()[:5]
    d[: dist.size] = dist
    rvec = cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel()
    return np.concatenate(
        [rvec, np.asarray(t, np.float64), [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d]
    )


def unpack(x: np.ndarray):
    """(R 3x3, t (3,), K 3x3, dist (5,)) of a parameter vector."""
    R = cv2.Rodrigues(x[:3])[0]
    K = np.array([[x[6], 0, x[8]], [0, x[7], x[9]], [0, 0, 1.0]])
    return R, x[3:6].copy(), K, x[10:15].copy()


def project(x: np.ndarray, X: np.ndarray, jac: bool = False):
    """Mono pixels (N, 2) of points X (N, 3) under parameters x; with ``jac`` also the
    (2N, 15) Jacobian, rows interleaved (u0, v0, u1, v1, ...)."""
    K = np.array([[x[6], 0, x[8]], [0, x[7], x[9]], [0, 0, 1.0]])
    uv, J = cv2.projectPoints(X.reshape(-1, 1, 3), x[:3], x[3:6], K, x[10:15])
    uv = uv.reshape(-1, 2)
    if not jac:
        return uv
    # OpenCV's columns: rvec, tvec, (fx, fy), (cx, cy), dist: our order exactly
    return uv, J[:, :15]


def depth_gain(x: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Pixels the mono projection moves per metre of RealSense depth error, per point (N,):
    a depth error slides the point along the RealSense ray, which the mono camera sees as a
    shift along its epipolar line (about f * baseline / z^2 per metre)."""
    z = X[:, 2:3]
    eps = 1e-3
    return np.linalg.norm(project(x, X * (1 + eps / z)) - project(x, X), axis=1) / eps


def sigmas(x, X, sigma_px: float, noise_at_1m: float) -> np.ndarray:
    """Per-point pixel standard deviation (N,): matching noise plus the RealSense depth noise
    (``noise_at_1m`` * z^2 metres) carried into the mono image."""
    sz = noise_at_1m * X[:, 2] ** 2
    return np.sqrt(sigma_px**2 + (depth_gain(x, X) * sz) ** 2)


def refine(x0, free, X, uv, sigma, f_scale: float = 2.0, max_nfev: int = 100):
    """Robust least squares (soft L1, scale ``f_scale`` standard deviations) over the free
    parameters. X (N, 3), uv (N, 2), sigma (N,). Returns the full parameter vector."""
    x0 = np.asarray(x0, np.float64)
    w = np.repeat(1.0 / sigma, 2)
    obs = uv.ravel()

    def full(p):
        x = x0.copy()
        x[free] = p
        return x

    def fun(p):
        return (project(full(p), X).ravel() - obs) * w

    def jac(p):
        return project(full(p), X, jac=True)[1][:, free] * w[:, None]

    r = least_squares(
        fun,
        x0[free],
        jac=jac,
        loss="soft_l1",
        f_scale=f_scale,
        x_scale="jac",
        max_nfev=max_nfev,
        tr_solver="lsmr",
    )
    return full(r.x)


def refit(x0, free, X, uv, sigma, f_scale: float = 2.0, steps: int = 5):
    """A few Gauss-Newton steps of the same robust problem as :func:`refine`, from x0 (soft L1
    as iteratively reweighted least squares: weight 1 / sqrt(1 + (r / f_scale)^2) per
    residual). For the bootstrap, whose replicates start next to their optimum: a tenth of
    ``least_squares``' cost for the same answer. Returns the full parameter vector."""
    x = np.asarray(x0, np.float64).copy()
    w = np.repeat(1.0 / sigma, 2)
    obs = uv.ravel()
    for _ in range(steps):
        uvp, J = project(x, X, jac=True)
        r = (uvp.ravel() - obs) * w
        J = J[:, free] * w[:, None]
        a = 1.0 / np.sqrt(1.0 + (r / f_scale) ** 2)  # the IRLS weight
        # normal equations, k x k (k <= 15): no SVD, which costs 100x more with BLAS threads
        # on a busy machine; the columns differ by orders of magnitude (radians, metres,
        # pixels), so they are scaled to unit length first
        A = np.einsum("ni,n,nj->ij", J, a, J)
        g = np.einsum("ni,n->i", J, a * r)
        d = np.sqrt(np.diag(A))
        d[d == 0] = 1.0
        try:
            dx = -np.linalg.solve(A / np.outer(d, d), g / d) / d
        except np.linalg.LinAlgError:
            break
        x[free] += dx
        if np.all(np.abs(dx) * d < 1e-6 * np.sqrt(len(r))):
            break
    return x


def errors(x, X, uv) -> np.ndarray:
    """Reprojection error in pixels (N,)."""
    return np.linalg.norm(project(x, X) - uv, axis=1)


def robust_sigma(e: np.ndarray) -> float:
    """Standard deviation of one pixel coordinate from 2-D error lengths e (N,), robustly: the
    median length of a 2-D Gaussian error is 1.1774 sigma."""
    return float(np.median(e) / 1.1774) if len(e) else np.inf


def covariance(x, free, X, uv, sigma) -> np.ndarray:
    """Gauss-Newton covariance of the free parameters (k x k), scaled by the residuals' own
    variance: what the data determine, before the bootstrap."""
    w = np.repeat(1.0 / sigma, 2)
    uvp, J = project(x, X, jac=True)
    J = J[:, free] * w[:, None]
    r = (uvp.ravel() - uv.ravel()) * w
    s2 = np.median(np.abs(r)) ** 2 / 0.6745**2  # robust residual variance
    try:
        return np.linalg.pinv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        return np.full((J.shape[1], J.shape[1]), np.inf)


def corner_effect(x, free, cov, size) -> np.ndarray:
    """For each free parameter, the standard deviation (px) of the projected image corner that
    its uncertainty alone causes: how well the data pin it down, in the unit that matters."""
    W, H = size
    R, t, K, dist = unpack(x)
    corner = cv2.undistortPoints(np.array([[[0.0, 0.0]]]), K, dist).reshape(2)
    Xc = (R.T @ (np.array([corner[0] * 3, corner[1] * 3, 3.0]) - t)).reshape(1, 3)
    _, J = project(x, Xc, jac=True)
    J = J[:, free]
    return np.sqrt(np.diag(cov)) * np.linalg.norm(J, axis=0)


def pnp_ransac(X, uv, cam, threshold_px: float, iterations: int):
    """``cv2.solvePnPRansac`` of points X (N, 3) against pixels uv (N, 2) of camera ``cam``:
    (R 3x3, t (3,), inlier indices) or None."""
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        X,
        uv,
        cam.K,
        cam.dist if cam.dist.size else None,
        reprojectionError=threshold_px,
        iterationsCount=iterations,
        confidence=0.999,
    )
    if not ok or inl is None:
        return None
    return cv2.Rodrigues(rvec)[0], tvec.ravel(), inl.ravel()


def dlt_init(X: np.ndarray, uv: np.ndarray, threshold_px: float, seed: int = 0):
    """Pooled DLT inside LO-RANSAC (``rigkit.transfer.resect_candidates`` on the
    metric points), then the RQ decomposition of P = K [R | t]. Returns (x, inlier mask) or
    None when no camera fits (too few points, or coplanar ones)."""
    from ..transfer import resect_candidates  # the DLT is shared with 'robust'

    z = X[:, 2]
    cands = resect_candidates(uv, X[:, :2] / z[:, None], z, threshold_px, seed=seed)
    if not cands:
        return None
    P, inl = cands[0].P, cands[0].inliers
    K, R, C = cv2.decomposeProjectionMatrix(P)[:3]
    K = K / K[2, 2]
    # decomposeProjectionMatrix may return K with negative diagonal entries: flip them into R
    S = np.diag(np.sign(np.diag(K)))
    K, R = K @ S, S @ R
    if np.linalg.det(R) < 0:
        return None  # a mirrored camera: the points are degenerate
    C = C[:3, 0] / C[3, 0]
    K[0, 1] = 0.0
    return pack(R, -R @ C, K, np.zeros(5)), inl
