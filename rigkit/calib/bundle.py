"""Joint refinement of all camera poses of a rig (intrinsics fixed), over every moment that two
or more cameras saw the board: a small bundle adjustment with SciPy's sparse least squares.

Chained pairwise poses each come from one pair's common views. Here every view of every
camera counts at once, so a moment seen only by cameras 1 and 3 still helps place both.
Unknowns: each non-reference camera's pose and each moment's board pose in the reference
frame. Residuals: reprojection errors in pixels, with a soft-L1 loss (1 px scale) so that a
stray corner cannot pull the solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from ..camera import Camera
from .detect import Detection
from .solve import usable


@dataclass
class BundleResult:
    """poses: name -> (R, t) (X_cam = R X_ref + t); rms_before / rms_after: px over all
    observations; frames: moments used; observations: (camera, moment) pairs used."""

    poses: dict[str, tuple[np.ndarray, np.ndarray]]
    rms_before: float
    rms_after: float
    frames: int
    observations: int


def _dist(cam: Camera):
    return cam.dist if cam.dist.size else None


def _to_T(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
    T[:3, 3] = np.ravel(tvec)
    return T


def bundle_adjust(
    cams: dict[str, Camera],
    dets: dict[str, dict[str, Detection]],
    poses: dict[str, tuple[np.ndarray, np.ndarray]],
    reference: str,
    min_corners: int = 6,
) -> BundleResult | None:
    """Refine ``poses`` (initial values, e.g. chained stereo) over all shared moments.

    dets: camera -> pairing key -> Detection. Returns None when no moment is seen by two
    cameras."""
    names = [n for n in cams if n != reference]
    obs = []  # (camera, frame index, Detection)
    keys = sorted({k for d in dets.values() for k in d})
    frames = []
    for k in keys:
        seen = [n for n in cams if k in dets[n] and usable(dets[n][k], min_corners) is None]
        if len(seen) < 2:
            continue
        frames.append(k)
        obs += [(n, len(frames) - 1, dets[n][k]) for n in seen]
    if not frames:
        return None
    # initial board pose of each moment, from the camera that saw the most corners
    T_cam = {n: np.eye(4) for n in cams}
    for n, (R, t) in poses.items():
        T_cam[n][:3, :3], T_cam[n][:3, 3] = R, t
    x0 = []
    for n in names:
        x0 += [*cv2.Rodrigues(T_cam[n][:3, :3])[0].ravel(), *T_cam[n][:3, 3]]
    for fi in range(len(frames)):
        n, _, d = max((o for o in obs if o[1] == fi), key=lambda o: len(o[2]))
        cam = cams[n]
        _, rv, tv = cv2.solvePnP(d.object_points, d.corners, cam.K, _dist(cam))
        T_ref_board = np.linalg.inv(T_cam[n]) @ _to_T(rv, tv)
        x0 += [*cv2.Rodrigues(T_ref_board[:3, :3])[0].ravel(), *T_ref_board[:3, 3]]
    x0 = np.array(x0)
    nc = len(names)
    col = {n: 6 * i for i, n in enumerate(names)}

    def residuals(x):
        out = []
        for n, fi, d in obs:
            Tb = _to_T(
                x[6 * (nc + fi) : 6 * (nc + fi) + 3], x[6 * (nc + fi) + 3 : 6 * (nc + fi) + 6]
            )
            Tc = (
                np.eye(4)
                if n == reference
                else _to_T(x[col[n] : col[n] + 3], x[col[n] + 3 : col[n] + 6])
            )
            T = Tc @ Tb
            rv = cv2.Rodrigues(T[:3, :3])[0]
            # float64 points: projectPoints answers in the points' dtype, and float32
            # residuals would make the solver work (and overflow) in single precision
            P = d.object_points.astype(np.float64)
            px, _ = cv2.projectPoints(P, rv, T[:3, 3], cams[n].K, _dist(cams[n]))
            out.append((px.reshape(-1, 2) - d.corners.astype(np.float64)).ravel())
        return np.concatenate(out)

    n_res = sum(2 * len(d) for _, _, d in obs)
    sparsity = lil_matrix((n_res, x0.size), dtype=np.int8)
    row = 0
    for n, fi, d in obs:
        rows = slice(row, row + 2 * len(d))
        sparsity[rows, 6 * (nc + fi) : 6 * (nc + fi) + 6] = 1
        if n != reference:
            sparsity[rows, col[n] : col[n] + 6] = 1
        row += 2 * len(d)
    r0 = residuals(x0)
    sol = least_squares(
        residuals, x0, jac_sparsity=sparsity, loss="soft_l1", f_scale=1.0,
        method="trf", max_nfev=200,
    )  # fmt: skip
    refined = {reference: (np.eye(3), np.zeros(3))}
    for n in names:
        T = _to_T(sol.x[col[n] : col[n] + 3], sol.x[col[n] + 3 : col[n] + 6])
        refined[n] = (T[:3, :3], T[:3, 3])
    return BundleResult(
        refined,
        float(np.sqrt(np.mean(r0.reshape(-1, 2) ** 2) * 2)),
        float(np.sqrt(np.mean(sol.fun.reshape(-1, 2) ** 2) * 2)),
        len(frames),
        len(obs),
    )
