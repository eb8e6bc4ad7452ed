"""Uncertainty and drift for self-calibration: standard deviations from blocks of points.

A block is one frame's points in one cell of a coarse grid over the mono image: errors that
points in one place share stay together. Three estimators over the same blocks (the
``uncertainty`` option of the self-calibration; docs/selfcal.md compares them over seeds):

- ``jackknife`` (default): the delete-one-block jackknife. The fit is redone without each
  block in turn (a few Gauss-Newton steps from the estimate); the covariance is
  (G - 1) / G * sum of the outer products of the G refits' deviations from their mean. It
  needs no noise model and, unlike the two below, is neither shrunk by blocks of high
  leverage (the sandwich) nor blown up by replicates that draw them twice or not at all (the
  bootstrap).
- ``sandwich``: the cluster-robust covariance of the soft-L1 fit, A^-1 B A^-1 (A the
  Gauss-Newton matrix, B the outer products of each block's summed gradient), with the
  small-sample factor G / (G - 1) (N - 1) / (N - k).
- ``bootstrap``: 40 replicates resampling blocks, each refitted from the estimate; sigma is
  the RMS deviation of the replicates.

Each covariance is carried to the reported quantities through their Jacobian (the bootstrap
measures them directly). What each sigma means: for a vector quantity (rotation, translation,
the projected position) the RMS length of its error, sqrt(trace of its covariance), and per
axis in ``translation_mm_xyz``; for fx its standard deviation in percent.
"""

from __future__ import annotations

import numpy as np

from ..rig import Rig
from . import selfcal_solve as so

DEPTHS = (1.0, 3.0, 10.0)  # metres: where the projected position's uncertainty is reported


def blocks(pts, size, n_cells: int) -> np.ndarray:
    """Block id (N,) of each point: frame x (n_cells x n_cells) image cell."""
    W, H = size
    cx = np.clip((pts.uv[:, 0] / W * n_cells).astype(int), 0, n_cells - 1)
    cy = np.clip((pts.uv[:, 1] / H * n_cells).astype(int), 0, n_cells - 1)
    return pts.frame * n_cells * n_cells + cy * n_cells + cx


def rig_pose(x):
    """(R, t) of the realsense camera in the rig convention (X_rs = R X_mono + t)."""
    R, t = so.unpack(x)[:2]
    return R.T, -R.T @ t


def angle_deg(Ra, Rb) -> float:
    """Angle (degrees) of the rotation between Ra and Rb, accurate for tiny angles too
    (cv2.Rodrigues returns 0 below 1e-5 rad)."""
    D = Ra @ Rb.T
    s = np.linalg.norm([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / 2
    return float(np.degrees(np.arctan2(s, (np.trace(D) - 1) / 2)))


def _rotvec_deg(D) -> np.ndarray:
    """Rotation vector (degrees) of a rotation matrix D near the identity, from its
    antisymmetric part (exact to first order; cv2.Rodrigues returns 0 below 1e-5 rad)."""
    v = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / 2
    return np.degrees(v)


def quantities(x, R0) -> np.ndarray:
    """The reported quantities of parameters x as one vector (13,): the rig rotation's
    deviation from R0 (rotation vector, degrees), the rig translation (mm), fx (px), and the
    mono pixels of the points 1, 3 and 10 m along the RealSense's optical axis (3 x 2)."""
    R, t = rig_pose(x)
    axis = np.array([[0, 0, d] for d in DEPTHS], float)
    return np.concatenate([_rotvec_deg(R @ R0.T), t * 1000, [x[6]], so.project(x, axis).ravel()])


def depth_sigma_pct(x, free, cov, X) -> float:
    """RMS over the points X (N x 3, RealSense frame, metres) of the 1-sigma relative error
    (%) of their depth in the mono camera, z = (R X + t)_z, that the covariance (k x k) of the
    free parameters causes: how far the rig alone moves the depth that ``auto`` carries."""
    idx = np.flatnonzero(free)

    def z(xx):
        R = so.unpack(xx)[0]
        return X @ R[2] + xx[5]

    z0 = z(x)
    J = np.zeros((len(X), len(idx)))
    for k, i in enumerate(idx):
        h = 1e-7 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        J[:, k] = (z(xp) - z(xm)) / (2 * h) / z0
    var = np.einsum("ni,ij,nj->n", J, cov, J)
    return float(100 * np.sqrt(np.mean(np.clip(var, 0, None))))


# the reported quantities' slices of quantities(): rotation, translation, fx, the 3 positions
_SLICES = {
    "rotation_deg": slice(0, 3),
    "translation_mm": slice(3, 6),
    "fx_pct": slice(6, 7),
    **{f"px_at_{d:g}m": slice(7 + 2 * j, 9 + 2 * j) for j, d in enumerate(DEPTHS)},
}


def _quantity_jacobian(x, free) -> np.ndarray:
    """Jacobian (13 x k) of :func:`quantities` over the free parameters (central differences)."""
    idx = np.flatnonzero(free)
    R0 = rig_pose(x)[0]
    J = np.zeros((13, len(idx)))
    for k, i in enumerate(idx):  # central differences: 13 quantities, a few points each
        h = 1e-7 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        J[:, k] = (quantities(xp, R0) - quantities(xm, R0)) / (2 * h)
    return J


def sigmas_from_cov(x, free, cov, X=None, dof=None) -> dict:
    """The reported standard deviations from the covariance (k x k) of the free parameters:
    a vector's sigma is the RMS length of its error (sqrt of its covariance's trace); with
    the points X (N x 3) also ``depth_pct`` (:func:`depth_sigma_pct`). dof: effective degrees
    of freedom per key (:func:`_effective_dof`): each sigma then becomes the half-width with a
    standard deviation's coverage, sigma * t_dof(0.8413) (``translation_mm_xyz`` and
    ``depth_pct`` with the translation's)."""
    J = _quantity_jacobian(x, free)
    Q = J @ cov @ J.T
    var = np.clip(np.diag(Q), 0, None)
    k = {key: _t_factor(dof[key]) if dof else 1.0 for key in _SLICES}
    out = {key: float(np.sqrt(var[sl].sum()) * k[key]) for key, sl in _SLICES.items()}
    out["fx_pct"] = out["fx_pct"] / x[6] * 100
    out["translation_mm_xyz"] = [float(v) * k["translation_mm"] for v in np.sqrt(var[3:6])]
    if X is not None:
        out["depth_pct"] = depth_sigma_pct(x, free, cov, X) * k["translation_mm"]
    return out


def _effective_dof(J, d) -> dict:
    """Welch-Satterthwaite degrees of freedom of each reported variance from the jackknife's
    deviations d (G x k): a variance that is a sum of G terms a_g counts as
    (sum a_g)^2 / sum a_g^2 degrees of freedom (G when the blocks weigh alike, about 1 when
    one block carries it all)."""
    dq = d @ J.T  # G x 13, each refit's deviation in the reported quantities
    out = {}
    for key, sl in _SLICES.items():
        a = (dq[:, sl] ** 2).sum(axis=1)
        s2 = float((a**2).sum())
        out[key] = float(a.sum() ** 2 / s2) if s2 > 0 else float(len(a))
    return out


def _t_factor(dof: float) -> float:
    """t_dof(0.8413) / 1: how much wider than an exactly known standard deviation an interval
    with the same coverage (68.3%) must be when the variance is estimated with ``dof``
    degrees of freedom (the GUM's coverage factor for one standard uncertainty)."""
    from scipy.special import stdtrit  # the t quantile, without importing scipy.stats (slow)

    return float(stdtrit(max(dof, 1.0), 0.841345))


def sandwich(x, free, pts, sig, c, size, f_scale: float = 2.0) -> dict:
    """Cluster-robust covariance of the soft-L1 fit over blocks (module docstring), as the
    reported standard deviations (:func:`bootstrap`'s keys)."""
    b = blocks(pts, size, _block_cells(pts, c))
    ids, inv = np.unique(b, return_inverse=True)
    w = np.repeat(1.0 / sig, 2)
    uvp, J = so.project(x, pts.X, jac=True)
    J = J[:, free] * w[:, None]
    r = (uvp.ravel() - pts.uv.ravel()) * w
    z2 = (r / f_scale) ** 2
    psi = r / np.sqrt(1 + z2)  # the soft-L1 loss's influence, and its derivative below
    A = J.T @ (J * ((1 + z2) ** -1.5)[:, None])
    score = np.zeros((len(ids), J.shape[1]))
    np.add.at(score, np.repeat(inv, 2), J * psi[:, None])
    G, N, k = len(ids), len(pts), J.shape[1]
    B = score.T @ score * (G / max(G - 1, 1)) * ((N - 1) / max(N - k, 1))
    try:
        Ai = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        Ai = np.linalg.pinv(A)
    out = sigmas_from_cov(x, free, Ai @ B @ Ai, pts.X)
    out["blocks"] = G
    return out


def jackknife(x, free, pts, sig, c, size) -> dict:
    """Delete-one-block jackknife covariance (module docstring), as the reported standard
    deviations (:func:`bootstrap`'s keys)."""
    b = blocks(pts, size, _block_cells(pts, c))
    ids, inv = np.unique(b, return_inverse=True)
    G = len(ids)
    if G < 3:
        return {**sandwich(x, free, pts, sig, c, size), "blocks": G}
    keep = [inv != k for k in range(G)]
    th = np.array([so.refit(x, free, pts.X[m], pts.uv[m], sig[m])[free] for m in keep])
    d = th - th.mean(axis=0)
    # a few blocks carry most of each variance (the near box pins fx, the corners the
    # rotation): its estimate has fewer degrees of freedom than blocks, so each sigma is
    # widened by its t factor (docs/selfcal.md, method step 7)
    dof = _effective_dof(_quantity_jacobian(x, free), d)
    out = sigmas_from_cov(x, free, (G - 1) / G * d.T @ d, pts.X, dof)
    out["blocks"] = G
    out["dof"] = {key: round(v, 1) for key, v in dof.items()}
    return out


def _block_cells(pts, c) -> int:
    """Cells per side of the blocks: ``block_cells``, or enough for about 25 blocks."""
    n_frames = int(pts.frame.max()) + 1 if len(pts) else 1
    return c["block_cells"] or max(3, int(np.ceil(np.sqrt(25 / n_frames))))


def uncertainty(x, free, pts, sig, c, rng, size) -> dict:
    """The standard deviations by the ``uncertainty`` option: ``jackknife``, ``sandwich`` or
    ``bootstrap``."""
    if c["uncertainty"] == "bootstrap":
        return bootstrap(x, free, pts, sig, c, rng, size)
    if c["uncertainty"] == "sandwich":
        return sandwich(x, free, pts, sig, c, size)
    return jackknife(x, free, pts, sig, c, size)


def bootstrap(x, free, pts, sig, c, rng, size) -> dict:
    """Standard deviations of the estimate x (RMS deviation of the replicates from it):
    rotation_deg, translation_mm (the rig's t), fx_pct, px_at_1m / 3m / 10m (a point on the
    RealSense's optical axis projected into the mono image). size: mono (W, H)."""
    b = blocks(pts, size, _block_cells(pts, c))
    ids, inv = np.unique(b, return_inverse=True)
    members = [np.flatnonzero(inv == k) for k in range(len(ids))]
    R0, t0 = rig_pose(x)
    axis = np.array([[0, 0, d] for d in DEPTHS], float)
    p0 = so.project(x, axis)
    rot, tr, fx, px, dev = [], [], [], [], []
    for _ in range(c["bootstrap"]):
        pick = rng.integers(0, len(ids), len(ids))
        idx = np.concatenate([members[k] for k in pick])
        xb = so.refit(x, free, pts.X[idx], pts.uv[idx], sig[idx])
        dev.append(xb[free] - x[free])
        Rb, tb = rig_pose(xb)
        rot.append(angle_deg(Rb, R0))
        tr.append((tb - t0) * 1000)
        fx.append((xb[6] - x[6]) / x[6] * 100)
        px.append(np.linalg.norm(so.project(xb, axis) - p0, axis=1))
    rms = lambda v: float(np.sqrt(np.mean(np.square(v), axis=0)))  # noqa: E731
    px = np.sqrt(np.mean(np.square(px), axis=0))
    tr = np.array(tr)
    out = {"rotation_deg": rms(rot), "translation_mm": rms(np.linalg.norm(tr, axis=1))}
    out["fx_pct"] = rms(fx)
    out.update({f"px_at_{d:g}m": float(v) for d, v in zip(DEPTHS, px, strict=True)})
    out["translation_mm_xyz"] = [float(v) for v in np.sqrt(np.mean(tr**2, axis=0))]
    dev = np.array(dev)
    out["depth_pct"] = depth_sigma_pct(x, free, dev.T @ dev / len(dev), pts.X)
    out["blocks"] = len(ids)
    return out


def drift(start: Rig, rig: Rig, sigma: dict, floor_deg: float = 0.05, floor_mm: float = 1.0):
    """How far the RealSense moved from the start rig: rotation (deg) and translation (mm),
    with the self-calibration's standard deviations; ``moved`` when either exceeds three
    standard deviations (and a floor of ``floor_deg`` / ``floor_mm``)."""
    T0 = start.transform("mono", "realsense")
    T1 = rig.transform("mono", "realsense")
    rot = angle_deg(T1[:3, :3], T0[:3, :3])
    dt = (T1[:3, 3] - T0[:3, 3]) * 1000
    tr = float(np.linalg.norm(dt))
    lim_r = max(3 * sigma["rotation_deg"], floor_deg)
    lim_t = max(3 * sigma["translation_mm"], floor_mm)
    return {
        "rotation_deg": round(rot, 4),
        "rotation_sigma_deg": round(sigma["rotation_deg"], 4),
        "translation_mm": round(tr, 3),
        "translation_sigma_mm": round(sigma["translation_mm"], 3),
        "translation_delta_mm": [round(float(v), 3) for v in dt],
        "moved": bool(rot > lim_r or tr > lim_t),
        "threshold": {"rotation_deg": round(lim_r, 4), "translation_mm": round(lim_t, 3)},
    }
