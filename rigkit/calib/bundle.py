"""Joint refinement of a rig over every moment that two or more cameras saw the board: a small
bundle adjustment with SciPy's sparse least squares.

Chained pairwise poses each come from one pair's common views. Here every view of every
camera counts at once, so a moment seen only by cameras 1 and 3 still helps place both.
Unknowns: each non-reference camera's pose, each moment's board pose in the reference frame,
and optionally the intrinsics of some cameras. Residuals: reprojection errors in pixels, with a
soft-L1 loss (1 px scale) so that a stray corner cannot pull the solution.

Refined intrinsics are regularised toward each camera's own calibration: a prior
``weight * (p - p0)^T I (p - p0)``, where ``I`` is the information matrix of the camera's own
views about its intrinsics (their Jacobian's normal matrix with the board poses marginalised,
:func:`intrinsics_information`). Where a camera's views pin its focal length down, the prior
holds it; where they do not (a small board near the image centre), the other cameras' views of
the same moments move it. ``weight`` 0 is an unregularised joint fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from ..camera import Camera
from .detect import Detection
from .solve import MODELS, usable

_DIST_INDEX = {"k1": 0, "k2": 1, "p1": 2, "p2": 3, "k3": 4, "k4": 5, "k5": 6, "k6": 7}


@dataclass
class BundleResult:
    """poses: name -> (R, t) (X_cam = R X_ref + t); cams: name -> Camera after the refinement
    (unchanged unless its intrinsics were refined); rms_before / rms_after: px over all
    observations; frames: moments used; observations: (camera, moment) pairs used;
    refined: cameras whose intrinsics were refined; weight: the prior's weight."""

    poses: dict[str, tuple[np.ndarray, np.ndarray]]
    rms_before: float
    rms_after: float
    frames: int
    observations: int
    cams: dict[str, Camera] | None = None
    refined: tuple[str, ...] = ()
    weight: float | None = None


def _dist(cam: Camera):
    return cam.dist if cam.dist.size else None


def _to_T(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
    T[:3, 3] = np.ravel(tvec)
    return T


def _n_dist(model: str) -> int:
    return 8 if model == "rational" else 5


def intrinsic_vector(cam: Camera, model: str) -> np.ndarray:
    """fx, fy, cx, cy and the distortion coefficients the model solves, as one vector."""
    d = np.zeros(_n_dist(model))
    d[: min(cam.dist.size, d.size)] = cam.dist[: d.size]
    return np.r_[cam.fx, cam.fy, cam.cx, cam.cy, [d[_DIST_INDEX[k]] for k in MODELS[model][1]]]


def camera_from_vector(cam: Camera, p: np.ndarray, model: str) -> Camera:
    """``cam`` with the intrinsics of :func:`intrinsic_vector`'s layout replaced by ``p``."""
    d = np.zeros(_n_dist(model))
    d[: min(cam.dist.size, d.size)] = cam.dist[: d.size]
    for i, k in enumerate(MODELS[model][1]):
        d[_DIST_INDEX[k]] = p[4 + i]
    K = np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1]])
    return Camera(cam.width, cam.height, K, d)


def intrinsics_information(
    cam: Camera, dets: list[Detection], poses: list[tuple[np.ndarray, np.ndarray]], model: str
) -> np.ndarray:
    """(P, P) information (normal) matrix, in 1/px^2 units of the residuals, of one camera's
    own views about its intrinsics in :func:`intrinsic_vector`'s layout, each view's board pose
    marginalised (Schur complement). dets and poses: the views and their (rvec, tvec)."""
    cols = [6, 7, 8, 9] + [10 + _DIST_INDEX[k] for k in MODELS[model][1]]
    dist = np.zeros(_n_dist(model))
    dist[: min(cam.dist.size, dist.size)] = cam.dist[: dist.size]
    info = np.zeros((len(cols), len(cols)))
    for d, (rv, tv) in zip(dets, poses, strict=True):
        P = d.object_points.astype(np.float64)
        _, J = cv2.projectPoints(P, np.asarray(rv, float), np.asarray(tv, float), cam.K, dist)
        A, B = J[:, cols], J[:, :6]
        BtB = B.T @ B
        info += A.T @ A - A.T @ B @ np.linalg.solve(BtB, B.T @ A)
    return info


def _soft_l1(r: np.ndarray) -> np.ndarray:
    """Residuals whose squares sum to the soft-L1 cost (scale 1 px): 2 (sqrt(1 + r^2) - 1)."""
    return np.sign(r) * np.sqrt(2 * (np.sqrt(1 + r * r) - 1))


def bundle_adjust(
    cams: dict[str, Camera],
    dets: dict[str, dict[str, Detection]],
    poses: dict[str, tuple[np.ndarray, np.ndarray]],
    reference: str,
    min_corners: int = 6,
    priors: dict[str, np.ndarray] | None = None,
    weight: float = 1.0,
    model: str = "k2p",
) -> BundleResult | None:
    """Refine ``poses`` (initial values, e.g. chained stereo) over all shared moments.

    dets: camera -> pairing key -> Detection. priors: camera -> information matrix
    (:func:`intrinsics_information`) for each camera whose intrinsics are refined too, toward
    its value in ``cams``, with the prior scaled by ``weight``. Returns None when no moment is
    seen by two cameras."""
    priors = priors or {}
    names = [n for n in cams if n != reference]
    free = [n for n in cams if n in priors]
    keys = sorted({k for d in dets.values() for k in d})
    frames, obs = [], []  # obs: (camera, frame index, Detection)
    for k in keys:
        seen = [n for n in cams if k in dets[n] and usable(dets[n][k], min_corners) is None]
        if len(seen) < 2:
            continue
        frames.append(k)
        obs += [(n, len(frames) - 1, dets[n][k]) for n in seen]
    if not frames:
        return None
    T_cam = {n: np.eye(4) for n in cams}
    for n, (R, t) in poses.items():
        T_cam[n][:3, :3], T_cam[n][:3, 3] = R, t
    nc, nf = len(names), len(frames)
    x0 = []
    for n in names:
        x0 += [*cv2.Rodrigues(T_cam[n][:3, :3])[0].ravel(), *T_cam[n][:3, 3]]
    for fi in range(nf):
        # initial board pose of each moment, from the camera that saw the most corners
        n, _, d = max((o for o in obs if o[1] == fi), key=lambda o: len(o[2]))
        _, rv, tv = cv2.solvePnP(d.object_points, d.corners, cams[n].K, _dist(cams[n]))
        T_ref_board = np.linalg.inv(T_cam[n]) @ _to_T(rv, tv)
        x0 += [*cv2.Rodrigues(T_ref_board[:3, :3])[0].ravel(), *T_ref_board[:3, 3]]
    p0 = {n: intrinsic_vector(cams[n], model) for n in free}
    icol, col = {}, 6 * (nc + nf)
    for n in free:
        icol[n] = col
        col += p0[n].size
    x0 = np.r_[np.array(x0), *[p0[n] for n in free]]
    chol = {n: np.linalg.cholesky(priors[n] + 1e-9 * np.eye(len(p0[n]))).T for n in free}
    # every corner's camera, moment and board point, so that one residual call is vectorised
    cam_of = np.concatenate([[names.index(n) + 1 if n != reference else 0] * len(d)
                             for n, _, d in obs])  # fmt: skip
    frame_of = np.concatenate([[fi] * len(d) for _, fi, d in obs])
    P = np.concatenate([d.object_points for _, _, d in obs]).astype(np.float64)
    seen_px = np.concatenate([d.corners for _, _, d in obs]).astype(np.float64)
    rows_of = {n: np.flatnonzero(cam_of == (names.index(n) + 1 if n != reference else 0))
               for n in cams}  # fmt: skip

    intr_cols = [6, 7, 8, 9] + [10 + _DIST_INDEX[k] for k in MODELS[model][1]]
    n_corner = len(P)

    def unpack(x):
        """Rotations, their derivatives (k, 3, 3) by cv2.Rodrigues, and translations."""
        poses6 = np.r_[np.zeros(6), x[: 6 * (nc + nf)]].reshape(-1, 6)  # row 0: the reference
        R = np.empty((len(poses6), 3, 3))
        D = np.empty((len(poses6), 3, 3, 3))
        for i, v in enumerate(poses6):
            R[i], J = cv2.Rodrigues(v[:3])
            D[i] = J.reshape(3, 3, 3)
        return (
            R[: nc + 1],
            D[: nc + 1],
            poses6[: nc + 1, 3:],
            R[nc + 1 :],
            D[nc + 1 :],
            poses6[nc + 1 :, 3:],
        )

    def project(x, with_jac=False):
        Rc, Dc, tc, Rb, Db, tb = unpack(x)
        Xr = np.einsum("nij,nj->ni", Rb[frame_of], P) + tb[frame_of]
        Xc = np.einsum("nij,nj->ni", Rc[cam_of], Xr) + tc[cam_of]
        px = np.empty_like(seen_px)
        Jpt = np.empty((n_corner, 2, 10 + _n_dist(model))) if with_jac else None
        z = np.zeros(3)
        for n in cams:
            rows = rows_of[n]
            cam = camera_from_vector(cams[n], x[icol[n] :], model) if n in free else cams[n]
            d = np.zeros(_n_dist(model))
            d[: min(cam.dist.size, d.size)] = cam.dist[: d.size]
            pr, J = cv2.projectPoints(Xc[rows], z, z, cam.K, d)
            px[rows] = pr.reshape(-1, 2)
            if with_jac:
                Jpt[rows] = J.reshape(-1, 2, J.shape[1])
        if not with_jac:
            return px
        Jp = Jpt[:, :, 3:6]  # d px / d X_cam: the tvec columns at a zero pose
        dXr = np.einsum("nkij,nj->nik", Db[frame_of], P)
        Jb = np.concatenate(
            [Jp @ np.einsum("nij,njk->nik", Rc[cam_of], dXr), Jp @ Rc[cam_of]], axis=2
        )
        Jc = np.concatenate([Jp @ np.einsum("nkij,nj->nik", Dc[cam_of], Xr), Jp], axis=2)
        return px, Jb, Jc, Jpt[:, :, intr_cols]

    def residuals(x):
        out = [_soft_l1((project(x) - seen_px).ravel())]
        for n in free:
            dp = x[icol[n] : icol[n] + p0[n].size] - p0[n]
            out.append(np.sqrt(weight) * (chol[n] @ dp))
        return np.concatenate(out)

    # the Jacobian's pattern: every corner's two rows against its moment's board pose, its
    # camera's pose (unless the reference) and its camera's intrinsics (when refined)
    corner = np.arange(n_corner)
    r2 = (2 * corner[:, None] + np.arange(2))[:, :, None]  # (N, 2, 1)
    rows_b = np.broadcast_to(r2, (n_corner, 2, 6))
    cols_b = np.broadcast_to((6 * (nc + frame_of))[:, None, None] + np.arange(6), rows_b.shape)
    moving = cam_of > 0
    rows_c = np.broadcast_to(r2[moving], (moving.sum(), 2, 6))
    cols_c = np.broadcast_to((6 * (cam_of[moving] - 1))[:, None, None] + np.arange(6), rows_c.shape)
    n_i = len(intr_cols)
    in_free = np.zeros(n_corner, bool)
    icol_of = np.zeros(n_corner, int)
    for n in free:
        in_free[rows_of[n]] = True
        icol_of[rows_of[n]] = icol[n]
    rows_i = np.broadcast_to(r2[in_free], (in_free.sum(), 2, n_i))
    cols_i = np.broadcast_to(icol_of[in_free][:, None, None] + np.arange(n_i), rows_i.shape)
    prior_rows, prior_cols, row = [], [], 2 * n_corner
    for n in free:
        rr, cc = np.meshgrid(np.arange(n_i) + row, np.arange(n_i) + icol[n], indexing="ij")
        prior_rows.append(rr.ravel())
        prior_cols.append(cc.ravel())
        row += n_i
    all_rows = np.concatenate([rows_b.ravel(), rows_c.ravel(), rows_i.ravel(), *prior_rows])
    all_cols = np.concatenate([cols_b.ravel(), cols_c.ravel(), cols_i.ravel(), *prior_cols])
    n_res = row
    prior_vals = np.concatenate([np.sqrt(weight) * chol[n].ravel() for n in free] or [[]])

    def jacobian(x):
        px, Jb, Jc, Ji = project(x, with_jac=True)
        r = px - seen_px
        f = _soft_l1(r)
        # d soft-L1 residual / d r = r / (f sqrt(1 + r^2)), 1 at r = 0
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where(np.abs(r) > 1e-9, r / (f * np.sqrt(1 + r * r)), 1.0)[:, :, None]
        vals = np.concatenate(
            [(Jb * g).ravel(), (Jc * g)[moving].ravel(), (Ji * g)[in_free].ravel(), prior_vals]
        )
        return csr_matrix((vals, (all_rows, all_cols)), shape=(n_res, x0.size)).toarray()

    r0 = project(x0) - seen_px
    sol = least_squares(
        residuals,
        x0,
        jac=jacobian,
        method="trf",
        x_scale="jac",
        tr_solver="exact",
        max_nfev=200,
    )
    r1 = project(sol.x) - seen_px
    refined = {reference: (np.eye(3), np.zeros(3))}
    for i, n in enumerate(names):
        T = _to_T(sol.x[6 * i : 6 * i + 3], sol.x[6 * i + 3 : 6 * i + 6])
        refined[n] = (T[:3, :3], T[:3, 3])
    out_cams = {
        n: camera_from_vector(cams[n], sol.x[icol[n] :], model) if n in free else cams[n]
        for n in cams
    }
    return BundleResult(
        refined,
        float(np.sqrt(np.mean(np.sum(r0**2, axis=1)))),
        float(np.sqrt(np.mean(np.sum(r1**2, axis=1)))),
        len(frames),
        len(obs),
        out_cams,
        tuple(free),
        weight if free else None,
    )
