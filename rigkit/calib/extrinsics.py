"""Extrinsics between cameras from simultaneous board views, chained to the reference camera.

Each camera pair is solved by ``stereoCalibrate``: first with both intrinsics fixed, then refined
jointly (kept only when it lowers the RMS without moving a focal length by more than 2%).
With more than two cameras, poses follow the spanning tree from the reference that uses the
pairs with the most common views. Poses map reference points into a camera:
``X_cam = R @ X_ref + t``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from .detect import Detection
from .multiview import natural
from .solve import MODELS, usable

log = logging.getLogger("rigkit.calib")
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass
class PairResult:
    """The pose of camera ``child`` relative to ``parent`` (``X_child = R @ X_parent + t``).

    rms: stereo RMS in px of the kept solution; rms_fixed: with the intrinsics fixed; joint:
    whether the joint refinement was kept (then cam_parent/cam_child hold refined intrinsics);
    views: the common view keys used; per_view: key -> stereo RMS px; rejected: key -> reason.
    """

    parent: str
    child: str
    R: np.ndarray
    t: np.ndarray
    rms: float
    rms_fixed: float
    joint: bool
    cam_parent: Camera
    cam_child: Camera
    views: list[str]
    per_view: dict[str, float] = field(default_factory=dict)
    rejected: dict[str, str] = field(default_factory=dict)

    @property
    def baseline(self) -> float:
        return float(np.linalg.norm(self.t))

    @property
    def angle_deg(self) -> float:
        return rotation_angle_deg(self.R)


def rotation_angle_deg(R: np.ndarray) -> float:
    """The angle of a 3x3 rotation matrix, in degrees."""
    return float(np.degrees(np.linalg.norm(cv2.Rodrigues(np.asarray(R, np.float64))[0])))


def common_views(a: dict[str, Detection], b: dict[str, Detection], min_corners: int = 6):
    """Corners seen in both cameras, matched by id: key -> (object pts, img a, img b) for each
    pairing key present in both with at least ``min_corners`` common corners off one line."""
    out = {}
    for k in sorted(set(a) & set(b), key=natural):
        ids, ia, ib = np.intersect1d(a[k].ids, b[k].ids, return_indices=True)
        if ids.size == 0:
            continue
        da = a[k].subset(ia)
        if usable(da, min_corners) is None:
            out[k] = (da.object_points, da.corners, b[k].corners[ib])
    return out


def _stereo(obs, ca: Camera, cb: Camera, flags: int, R=None, t=None):
    obj = [o.reshape(-1, 1, 3) for o, _, _ in obs]
    ia = [p.reshape(-1, 1, 2) for _, p, _ in obs]
    ib = [p.reshape(-1, 1, 2) for _, _, p in obs]
    da = ca.dist if ca.dist.size else np.zeros(5)
    db = cb.dist if cb.dist.size else np.zeros(5)
    R0 = np.eye(3) if R is None else R
    t0 = np.zeros((3, 1)) if t is None else t.reshape(3, 1)
    try:
        out = cv2.stereoCalibrateExtended(
            obj,
            ia,
            ib,
            ca.K.copy(),
            da.copy(),
            cb.K.copy(),
            db.copy(),
            ca.size,
            R0.copy(),
            t0.copy(),
            flags=flags,
            criteria=_CRITERIA,
        )
    except cv2.error as exc:
        raise RigkitError(f"OpenCV could not solve the stereo calibration ({exc.err})") from None
    rms, K1, d1, K2, d2, R, T = out[:7]
    per_view = np.sqrt(np.mean(np.asarray(out[-1]) ** 2, axis=1))
    return (
        rms,
        Camera(*ca.size, K1, d1.ravel()),
        Camera(*cb.size, K2, d2.ravel()),
        R,
        T.ravel(),
        per_view,
    )


def calibrate_pair(
    parent: str,
    child: str,
    cam_parent: Camera,
    cam_child: Camera,
    det_parent: dict[str, Detection],
    det_child: dict[str, Detection],
    model: str = "k2p",
    refine: bool = True,
    min_corners: int = 6,
    min_views: int = 1,
) -> PairResult:
    """Solve the pose of ``child`` relative to ``parent`` from views keyed by pairing key."""
    obs = common_views(det_parent, det_child, min_corners)
    if len(obs) < min_views:
        raise RigkitError(
            f"cameras {parent} and {child} have no common view with at least {min_corners} "
            "shared board corners, so their relative pose cannot be found"
            if not obs
            else f"cameras {parent} and {child} share only {len(obs)} views ({min_views} needed)"
        )
    keys = list(obs)
    rms0, _, _, R, t, pv = _stereo(obs.values(), cam_parent, cam_child, cv2.CALIB_FIX_INTRINSIC)
    rejected = {}
    med = float(np.median(pv))
    bad = [k for k, e in zip(keys, pv, strict=True) if e > max(3 * med, 1.0)]
    if bad and len(keys) - len(bad) >= max(min_views, 1):
        for k in bad:
            e = float(pv[keys.index(k)])
            rejected[k] = f"stereo RMS {e:.2f} px, {e / med:.1f} x the median {med:.2f} px"
            log.info(f"pair {parent}-{child}: rejected view {k} ({rejected[k]})")
        keys = [k for k in keys if k not in bad]
        obs = {k: obs[k] for k in keys}
        rms0, _, _, R, t, pv = _stereo(obs.values(), cam_parent, cam_child, cv2.CALIB_FIX_INTRINSIC)
    result = PairResult(
        parent,
        child,
        R,
        t,
        rms0,
        rms0,
        False,
        cam_parent,
        cam_child,
        keys,
        dict(zip(keys, map(float, pv), strict=True)),
        rejected,
    )
    if not refine or len(keys) < 3:
        return result
    flags = cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_USE_EXTRINSIC_GUESS | MODELS[model][0]
    rms1, ca, cb, R1, t1, pv1 = _stereo(obs.values(), cam_parent, cam_child, flags, R, t)
    moved = max(
        abs(ca.fx / cam_parent.fx - 1),
        abs(cb.fx / cam_child.fx - 1),
        abs(ca.fy / cam_parent.fy - 1),
        abs(cb.fy / cam_child.fy - 1),
    )
    if rms1 < rms0 and moved < 0.02:
        result = PairResult(
            parent,
            child,
            R1,
            t1,
            rms1,
            rms0,
            True,
            ca,
            cb,
            keys,
            dict(zip(keys, map(float, pv1), strict=True)),
            rejected,
        )
    else:
        why = "did not lower the RMS" if rms1 >= rms0 else f"moved a focal length {moved:.1%}"
        log.info(
            f"pair {parent}-{child}: kept the fixed-intrinsics solution (joint refinement {why})"
        )
    return result


def spanning_tree(detections: dict[str, dict[str, Detection]], reference: str, min_corners=6):
    """Edges (parent, child) from the reference, chosen greedily by most common views (Prim).

    Raises when a camera shares no usable view with any camera already connected."""
    names = list(detections)
    counts = {}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            n = len(common_views(detections[a], detections[b], min_corners))
            counts[(a, b)] = counts[(b, a)] = n
    done, edges = [reference], []
    while len(done) < len(names):
        # most common views first; on a tie a direct link to the reference (no chaining)
        best = max(
            ((p, c) for p in done for c in names if c not in done),
            key=lambda e: (counts[e], e[0] == reference),
        )
        if counts[best] == 0:
            lost = [c for c in names if c not in done]
            raise RigkitError(
                f"camera {lost[0]} has no common view of the board with "
                f"{', '.join(sorted(done))}, so it cannot be placed in the rig"
            )
        edges.append(best)
        done.append(best[1])
    return edges, counts


def chain(edges_poses: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]], reference: str):
    """Compose parent->child poses into reference->camera poses. Returns name -> (R, t).

    edges_poses: (parent, child) -> (R 3x3, t 3 metres), ``X_child = R @ X_parent + t``.
    Raises RigkitError naming the cameras when an edge's parent never links to ``reference``
    (a pass that places nothing would otherwise repeat for ever).
    """
    poses = {reference: (np.eye(3), np.zeros(3))}
    pending = dict(edges_poses)
    while pending:
        placed = False
        for (p, c), (R, t) in list(pending.items()):
            if p in poses:
                Rp, tp = poses[p]
                poses[c] = (R @ Rp, R @ tp + t)
                del pending[(p, c)]
                placed = True
        if not placed:
            cut = sorted({c for _, c in pending})
            raise RigkitError(
                f"camera(s) {', '.join(cut)} have no chain of shared board views to the "
                f"reference {reference!r}"
            )
    return poses
