"""Intrinsics of one camera from board views, with iterative outlier rejection, and the
cross-validation of a model against itself (two halves of the views, mrcal's idea).

Residuals are in pixels; an RMS is over all corners (``sqrt(mean(|r|^2))``), as OpenCV reports.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from .detect import Detection

log = logging.getLogger("rigkit.calib")

# distortion models: name -> (calibrateCamera flags, coefficient names solved for)
MODELS = {
    "k1": (cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, ("k1",)),
    "k2": (cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, ("k1", "k2")),
    "k2p": (cv2.CALIB_FIX_K3, ("k1", "k2", "p1", "p2")),
    "k3": (0, ("k1", "k2", "p1", "p2", "k3")),
    "rational": (cv2.CALIB_RATIONAL_MODEL, ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")),
}
_STD_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass
class Intrinsics:
    """One camera's calibration.

    camera: the result; rms: px over the used views; per_view: key -> RMS px; std: parameter ->
    standard deviation (px for fx..cy, unitless for distortion; empty when fixed); used: view keys
    in the solution; rejected: key -> reason; rejected_corners: key -> dropped corner ids;
    poses: key -> (rvec (3,), tvec (3,) metres) of the board in the camera; fixed: given, not
    solved.
    """

    camera: Camera
    rms: float
    per_view: dict[str, float]
    std: dict[str, float]
    used: list[str]
    rejected: dict[str, str] = field(default_factory=dict)
    rejected_corners: dict[str, list[int]] = field(default_factory=dict)
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    fixed: bool = False


def usable(d: Detection, min_corners: int) -> str | None:
    """Why a view cannot constrain a calibration, or None when it can."""
    if len(d) < min_corners:
        return f"too few corners ({len(d)}, at least {min_corners} needed)"
    p = d.object_points[:, :2].astype(np.float64)
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if s[1] < 0.05 * s[0]:
        return "its corners lie on one line"
    return None


def _solve(dets: list[Detection], size, flags: int):
    obj = [d.object_points.reshape(-1, 1, 3) for d in dets]
    img = [d.corners.reshape(-1, 1, 2) for d in dets]
    n_dist = 8 if flags & cv2.CALIB_RATIONAL_MODEL else 5
    try:
        rms, K, dist, rv, tv, std, _, _ = cv2.calibrateCameraExtended(
            obj, img, tuple(size), None, np.zeros(n_dist), flags=flags, criteria=_CRITERIA
        )
    except cv2.error as exc:
        raise RigkitError(f"OpenCV could not solve the calibration ({exc.err})") from None
    return rms, K, dist.ravel(), [r.ravel() for r in rv], [t.ravel() for t in tv], std.ravel()


def _residuals(d: Detection, K, dist, rvec, tvec) -> np.ndarray:
    """(N,) pixel distances between detected and reprojected corners."""
    px, _ = cv2.projectPoints(d.object_points.reshape(-1, 1, 3), rvec, tvec, K, dist)
    return np.linalg.norm(px.reshape(-1, 2) - d.corners, axis=1)


def calibrate_intrinsics(
    name: str,
    detections: dict[str, Detection],
    size: tuple[int, int],
    model: str = "k2p",
    min_corners: int = 6,
    min_views: int = 4,
    reject: bool = True,
    view_factor: float = 3.0,
    corner_factor: float = 5.0,
    min_outlier_px: float = 1.0,
) -> Intrinsics:
    """``calibrateCameraExtended`` over the usable views of one camera.

    detections: view key -> Detection; size: (width, height). With ``reject``, repeatedly drop
    the worst view (its RMS above ``view_factor`` x the median and ``min_outlier_px``) or the
    corners whose residual exceeds ``corner_factor`` x the RMS and ``min_outlier_px``, keeping
    each drop only while the RMS falls. Every rejection is logged.
    """
    if model not in MODELS:
        raise RigkitError(f"unknown distortion model {model!r}; choose from {', '.join(MODELS)}")
    flags = MODELS[model][0]
    rejected, keep = {}, {}
    for k, d in detections.items():
        why = usable(d, min_corners)
        if why:
            rejected[k] = why
        else:
            keep[k] = d
    if len(keep) < min_views:
        raise RigkitError(
            f"camera {name}: only {len(keep)} {'view shows' if len(keep) == 1 else 'views show'}"
            f" enough of the board (at least "
            f"{min_corners} corners, not on one line); calibrating needs at least {min_views}"
        )
    dropped_corners: dict[str, list[int]] = {}
    sol = _solve(list(keep.values()), size, flags)
    for _ in range(50 if reject else 0):
        rms, K, dist, rv, tv, _ = sol
        keys = list(keep)
        res = [_residuals(keep[k], K, dist, rv[i], tv[i]) for i, k in enumerate(keys)]
        view_rms = np.array([np.sqrt(np.mean(r**2)) for r in res])
        worst = int(np.argmax(view_rms))
        med = float(np.median(view_rms))
        trial, note, corner_drop = None, None, {}
        if len(keep) > min_views and view_rms[worst] > max(view_factor * med, min_outlier_px):
            trial = {k: d for k, d in keep.items() if k != keys[worst]}
            note = (
                keys[worst],
                f"view RMS {view_rms[worst]:.2f} px, {view_rms[worst] / med:.1f}"
                f" x the median {med:.2f} px",
            )
        else:
            limit = max(corner_factor * rms, min_outlier_px)
            trial = {}
            for k, r in zip(keys, res, strict=True):
                bad = r > limit
                if bad.any():
                    corner_drop[k] = keep[k].ids[bad].tolist()
                    sub = keep[k].subset(~bad)
                    if usable(sub, min_corners) is None:
                        trial[k] = sub
                else:
                    trial[k] = keep[k]
            if not corner_drop or len(trial) < min_views:
                break
        new = _solve(list(trial.values()), size, flags)
        if new[0] >= rms:
            break  # the drop did not lower the RMS: the data is consistent as it is
        if note:
            rejected[note[0]] = note[1]
            log.info(f"camera {name}: rejected view {note[0]} ({note[1]})")
        else:
            for k, ids in corner_drop.items():
                dropped_corners.setdefault(k, []).extend(ids)
                log.info(
                    f"camera {name}: rejected {len(ids)} corner(s) {ids} in view {k} "
                    f"(residual above {max(corner_factor * rms, min_outlier_px):.2f} px)"
                )
                if k not in trial:
                    rejected[k] = "too few corners left after dropping outlier corners"
                    log.info(f"camera {name}: rejected view {k} ({rejected[k]})")
        keep, sol = trial, new
    rms, K, dist, rv, tv, std = sol
    keys = list(keep)
    cam = Camera(size[0], size[1], K, dist)
    per_view = {
        k: float(np.sqrt(np.mean(_residuals(keep[k], K, dist, rv[i], tv[i]) ** 2)))
        for i, k in enumerate(keys)
    }
    solved = ("fx", "fy", "cx", "cy") + MODELS[model][1]
    stds = {n: float(std[i]) for i, n in enumerate(_STD_NAMES) if n in solved}
    poses = {k: (rv[i], tv[i]) for i, k in enumerate(keys)}
    return Intrinsics(cam, float(rms), per_view, stds, keys, rejected, dropped_corners, poses)


def fixed_intrinsics(
    name: str, camera: Camera, detections: dict[str, Detection], min_corners: int = 6
) -> Intrinsics:
    """Board poses and residuals of every usable view for a camera whose intrinsics are given
    (for example a RealSense's factory calibration); nothing about the camera is solved."""
    rejected, per_view, poses, sq, n = {}, {}, {}, 0.0, 0
    dist = camera.dist if camera.dist.size else None
    for k, d in detections.items():
        why = usable(d, min_corners)
        if why:
            rejected[k] = why
            continue
        ok, rvec, tvec = cv2.solvePnP(d.object_points, d.corners, camera.K, dist)
        if not ok:
            rejected[k] = "no board pose fits its corners"
            continue
        r = _residuals(d, camera.K, dist, rvec, tvec)
        per_view[k] = float(np.sqrt(np.mean(r**2)))
        poses[k] = (rvec.ravel(), tvec.ravel())
        sq += float(np.sum(r**2))
        n += r.size
    if not poses:
        raise RigkitError(f"camera {name}: no view shows at least {min_corners} board corners")
    return Intrinsics(
        camera, float(np.sqrt(sq / n)), per_view, {}, list(poses), rejected, {}, poses, True
    )


# -- cross-validation -------------------------------------------------------------------------
def projection_difference(a: Camera, b: Camera, grid: tuple[int, int] = (40, 30)) -> dict:
    """How differently two models of one camera project the same rays, in pixels.

    Pixels on a grid over the whole image are unprojected with ``a``, turned by the rotation that
    best aligns the two models' rays (their camera frames may differ by a small rotation, which
    no one can observe), and projected with ``b``. Returns max, p95 and median distances (px).
    """
    gx, gy = grid
    u, v = np.meshgrid(np.linspace(0, a.width - 1, gx), np.linspace(0, a.height - 1, gy))
    px = np.stack([u.ravel(), v.ravel()], axis=1)

    def unit_rays(cam):
        n = cam.undistort_points(px)
        r = np.column_stack([n, np.ones(len(n))])
        return r / np.linalg.norm(r, axis=1, keepdims=True)

    ra, rb = unit_rays(a), unit_rays(b)
    U, _, Vt = np.linalg.svd(rb.T @ ra)  # Kabsch: R = argmin |R ra - rb|
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    proj = b.project(ra @ R.T)
    d = np.linalg.norm(proj - px, axis=1)
    d = np.where(np.isfinite(d), d, np.inf)
    return {
        "max_px": float(d.max()),
        "p95_px": float(np.percentile(d, 95)),
        "median_px": float(np.median(d)),
    }


def cross_validate(
    name: str,
    intr: Intrinsics,
    detections: dict[str, Detection],
    model: str,
    min_corners: int = 6,
) -> dict:
    """Calibrate on the even and the odd used views separately and compare the two models over
    the whole image (:func:`projection_difference`). Returns a dict for the report."""
    keys = intr.used
    halves = [keys[0::2], keys[1::2]]
    if intr.fixed or min(len(h) for h in halves) < 3:
        why = "intrinsics were given" if intr.fixed else "fewer than 6 views"
        return {"skipped": why}
    cams = []
    for h in halves:
        sub = {k: detections[k] for k in h}
        try:
            res = calibrate_intrinsics(
                name, sub, intr.camera.size, model, min_corners, min_views=3, reject=False
            )
        except RigkitError as exc:
            return {"skipped": str(exc)}
        cams.append(res.camera)
    out = projection_difference(cams[0], cams[1])
    out["views"] = [len(h) for h in halves]
    out["fx"] = [c.fx for c in cams]
    out["fy"] = [c.fy for c in cams]
    return out
