"""Uncertainty and drift for self-calibration: a bootstrap over blocks of points.

A block is one frame's points in one cell of a coarse grid over the mono image. Resampling
blocks (not single points) keeps what errors points in one place share, and works for a single
frame too. Each replicate refits the same free parameters from the estimate (a few Gauss-Newton
steps, analytic Jacobian), so 40 replicates cost well under a second.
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


def bootstrap(x, free, pts, sig, c, rng, size) -> dict:
    """Standard deviations of the estimate x (RMS deviation of the replicates from it):
    rotation_deg, translation_mm (the rig's t), fx_pct, px_at_1m / 3m / 10m (a point on the
    RealSense's optical axis projected into the mono image). size: mono (W, H)."""
    n_frames = int(pts.frame.max()) + 1 if len(pts) else 1
    b = blocks(pts, size, c["block_cells"] or max(3, int(np.ceil(np.sqrt(25 / n_frames)))))
    ids, inv = np.unique(b, return_inverse=True)
    members = [np.flatnonzero(inv == k) for k in range(len(ids))]
    R0, t0 = rig_pose(x)
    axis = np.array([[0, 0, d] for d in DEPTHS], float)
    p0 = so.project(x, axis)
    rot, tr, fx, px = [], [], [], []
    for _ in range(c["bootstrap"]):
        pick = rng.integers(0, len(ids), len(ids))
        idx = np.concatenate([members[k] for k in pick])
        xb = so.refit(x, free, pts.X[idx], pts.uv[idx], sig[idx])
        Rb, tb = rig_pose(xb)
        rot.append(angle_deg(Rb, R0))
        tr.append(np.linalg.norm(tb - t0) * 1000)
        fx.append((xb[6] - x[6]) / x[6] * 100)
        px.append(np.linalg.norm(so.project(xb, axis) - p0, axis=1))
    rms = lambda v: float(np.sqrt(np.mean(np.square(v), axis=0)))  # noqa: E731
    px = np.sqrt(np.mean(np.square(px), axis=0))
    out = {"rotation_deg": rms(rot), "translation_mm": rms(tr), "fx_pct": rms(fx)}
    out.update({f"px_at_{d:g}m": float(v) for d, v in zip(DEPTHS, px, strict=True)})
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
