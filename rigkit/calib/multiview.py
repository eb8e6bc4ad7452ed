"""The multi-view RMS: how well a calibrated rig explains moments that several cameras saw.

Single-view RMS fits a free board pose to each camera's view, so a focal length that trades
against distance, or a pose between cameras that is a little off, costs it nothing. Here one
rigid 6-dof board pose per moment is fitted over every camera that saw the board at that moment
(the calibration held fixed), and the reprojection RMS of all those views together is reported,
per camera and overall. Only moments that two or more cameras saw count: a moment seen by one
camera is a single-view fit.

The 2-fold cross-validation (:func:`fold_keys`) splits the moments into the even and the odd
ones in natural order; the pipeline calibrates on one half and scores the other with this
function.

Residuals are in pixels, the RMS over corners is ``sqrt(mean(|r|^2))`` (OpenCV's definition),
with a plain squared loss: a judge must not down-weight what it does not like.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..camera import Camera
from .detect import Detection
from .solve import usable


@dataclass
class MultiviewScore:
    """sq: camera -> sum of squared corner residuals (px^2); n: camera -> corners scored;
    moments: the pairing keys scored. ``rms`` and ``per_camera`` derive from them, so that two
    scores (the two folds) pool by adding."""

    sq: dict[str, float] = field(default_factory=dict)
    n: dict[str, int] = field(default_factory=dict)
    moments: list[str] = field(default_factory=list)

    @property
    def rms(self) -> float:
        total = sum(self.n.values())
        return float(np.sqrt(sum(self.sq.values()) / total)) if total else float("nan")

    @property
    def per_camera(self) -> dict[str, float]:
        return {c: float(np.sqrt(self.sq[c] / self.n[c])) for c in self.n if self.n[c]}

    def __add__(self, other: MultiviewScore) -> MultiviewScore:
        names = list(dict.fromkeys([*self.n, *other.n]))
        return MultiviewScore(
            {c: self.sq.get(c, 0.0) + other.sq.get(c, 0.0) for c in names},
            {c: self.n.get(c, 0) + other.n.get(c, 0) for c in names},
            self.moments + other.moments,
        )

    def to_dict(self) -> dict:
        return {
            "rms_px": self.rms,
            "per_camera_rms_px": self.per_camera,
            "moments": len(self.moments),
            "corners": dict(self.n),
        }


def natural(k: str):
    """Sort key: numeric keys by value, then the others by name."""
    return (0, int(k), "") if k.isdigit() else (1, 0, k)


def shared_moments(dets: dict[str, dict[str, Detection]], min_corners: int = 6) -> list[str]:
    """Pairing keys where at least two cameras have a usable view, in natural order.

    dets: camera -> pairing key -> Detection."""
    keys = sorted({k for d in dets.values() for k in d}, key=natural)
    return [
        k
        for k in keys
        if sum(k in d and usable(d[k], min_corners) is None for d in dets.values()) >= 2
    ]


def fold_keys(keys) -> tuple[set[str], set[str]]:
    """The even and the odd keys in natural order (the two folds of the cross-validation)."""
    order = sorted(keys, key=natural)
    return set(order[0::2]), set(order[1::2])


def block_keys(keys) -> tuple[set[str], set[str]]:
    """The first and the second half of the keys in natural order (contiguous folds)."""
    order = sorted(keys, key=natural)
    half = len(order) // 2
    return set(order[:half]), set(order[half:])


def _T(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3))[0]
    T[:3, 3] = np.ravel(tvec)
    return T


def _project(cam: Camera, T: np.ndarray, P: np.ndarray) -> np.ndarray:
    rv = cv2.Rodrigues(T[:3, :3])[0]
    px, _ = cv2.projectPoints(P, rv, T[:3, 3], cam.K, cam.dist if cam.dist.size else None)
    return px.reshape(-1, 2)


def fit_moment(
    cams: dict[str, Camera],
    T_cam: dict[str, np.ndarray],
    obs: dict[str, Detection],
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """One rigid board pose over every camera in ``obs`` (camera -> Detection).

    T_cam: camera -> 4x4 reference -> camera. Returns the 4x4 board -> reference pose and, per
    camera, the (N, 2) residuals in pixels (projected minus detected)."""
    pts = {n: d.object_points.astype(np.float64) for n, d in obs.items()}
    seen = {n: d.corners.astype(np.float64) for n, d in obs.items()}

    def res(x):
        Tb = _T(x[:3], x[3:])
        return np.concatenate(
            [(_project(cams[n], T_cam[n] @ Tb, pts[n]) - seen[n]).ravel() for n in obs]
        )

    # start from each camera's own PnP and keep the start that explains all views best: a
    # single planar PnP can flip, and the camera with the most corners is not always right
    starts = []
    for n in obs:
        cam = cams[n]
        ok, rv, tv = cv2.solvePnP(pts[n], seen[n], cam.K, cam.dist if cam.dist.size else None)
        if ok:
            Tb = np.linalg.inv(T_cam[n]) @ _T(rv, tv)
            starts.append(np.r_[cv2.Rodrigues(Tb[:3, :3])[0].ravel(), Tb[:3, 3]])
    x0 = min(starts, key=lambda x: float(np.sum(res(x) ** 2)))
    sol = least_squares(res, x0, method="lm", xtol=1e-12, ftol=1e-12)
    r = sol.fun.reshape(-1, 2)
    out, i = {}, 0
    for n, d in obs.items():
        out[n] = r[i : i + len(d)]
        i += len(d)
    return _T(sol.x[:3], sol.x[3:]), out


def multiview_score(
    cams: dict[str, Camera],
    poses: dict[str, tuple[np.ndarray, np.ndarray]],
    dets: dict[str, dict[str, Detection]],
    keys=None,
    min_corners: int = 6,
) -> MultiviewScore:
    """Score a calibrated rig on the moments that two or more cameras saw.

    cams: name -> Camera; poses: name -> (R, t), ``X_cam = R @ X_ref + t``; dets: name ->
    pairing key -> Detection; keys: the moments to score (default: all shared ones)."""
    T_cam = {}
    for n in cams:
        R, t = poses[n]
        T_cam[n] = np.eye(4)
        T_cam[n][:3, :3], T_cam[n][:3, 3] = R, t
    wanted = None if keys is None else set(keys)
    score = MultiviewScore({n: 0.0 for n in cams}, {n: 0 for n in cams})
    for k in shared_moments({n: dets.get(n, {}) for n in cams}, min_corners):
        if wanted is not None and k not in wanted:
            continue
        obs = {
            n: dets[n][k]
            for n in cams
            if k in dets.get(n, {}) and usable(dets[n][k], min_corners) is None
        }
        _, res = fit_moment(cams, T_cam, obs)
        for n, r in res.items():
            score.sq[n] += float(np.sum(r**2))
            score.n[n] += len(r)
        score.moments.append(k)
    return score
