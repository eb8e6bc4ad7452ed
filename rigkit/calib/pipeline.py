"""The whole calibration: detections of every camera in, a Rig and everything the report needs
out. ``calibrate_sources`` also reads the images or videos; ``calibrate_views`` starts from
detections (tests and synthetic data use it directly).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from ..rig import Rig
from .board import BoardSpec
from .bundle import BundleResult, bundle_adjust
from .detect import BoardDetector, CameraViews, Detection, detect_views, pair_keys, timestamp_keys
from .extrinsics import PairResult, calibrate_pair, chain, spanning_tree
from .multiview import MultiviewScore, fold_keys, multiview_score, shared_moments
from .solve import Intrinsics, calibrate_intrinsics, cross_validate, fixed_intrinsics

log = logging.getLogger("rigkit.calib")


@dataclass
class Calibration:
    """A calibrated rig and the evidence behind it (see rigkit.calib.report)."""

    rig: Rig
    board: BoardSpec
    views: dict[str, CameraViews]
    intrinsics: dict[str, Intrinsics]
    pairs: list[PairResult]
    cross: dict[str, dict]
    model: str
    pairing: dict[str, dict[str, str]]
    bundle: BundleResult | None = None
    multiview: dict | None = None


def calibrate_sources(
    board: BoardSpec,
    sources: dict[str, str],
    reference: str | None = None,
    fixed: dict[str, Camera] | None = None,
    model: str = "k2p",
    every: int = 1,
    timestamps: str | None = None,
    progress=None,
    **options,
) -> Calibration:
    """Detect the board in each camera's images or video (name -> folder, glob or video) and
    calibrate. See :func:`calibrate_views` for the rest."""
    if not sources:
        raise RigkitError("give at least one --camera NAME=IMAGES_OR_VIDEO")
    detector = BoardDetector(board)
    views = {n: detect_views(n, s, detector, every, progress) for n, s in sources.items()}
    for n, v in views.items():
        log.info(
            f"camera {n}: {v.size[0]}x{v.size[1]}, board found in {len(v.detections)} of "
            f"{v.n_frames} frames"
        )
    pairing = timestamp_keys(timestamps, views, sources) if timestamps else pair_keys(views)
    return calibrate_views(board, views, pairing, reference, fixed, model, **options)


def _clean(d: dict[str, Detection], intr: Intrinsics) -> dict[str, Detection]:
    """The used views of a camera without their rejected corners."""
    out = {}
    for k in intr.used:
        drop = intr.rejected_corners.get(k)
        out[k] = d[k].subset(~np.isin(d[k].ids, drop)) if drop else d[k]
    return out


def _fit_size(name: str, cam: Camera, size: tuple[int, int]) -> Camera:
    if cam.size == tuple(size):
        return cam
    if abs(cam.width / cam.height - size[0] / size[1]) > 0.01:
        raise RigkitError(
            f"camera {name}: the fixed intrinsics are for {cam.width}x{cam.height} but its "
            f"images are {size[0]}x{size[1]}, a different aspect ratio"
        )
    log.info(f"camera {name}: scaling the fixed intrinsics from {cam.width}x{cam.height}")
    return cam.scaled(*size)


def calibrate_views(
    board: BoardSpec,
    views: dict[str, CameraViews],
    pairing: dict[str, dict[str, str]],
    reference: str | None = None,
    fixed: dict[str, Camera] | None = None,
    model: str = "k2p",
    min_corners: int | None = None,
    min_views: int = 4,
    reject: bool = True,
    refine: bool = True,
    cross_validation: bool = True,
    bundle_adjustment: bool = True,
    multiview: bool = True,
) -> Calibration:
    """Intrinsics of every camera (or the given ``fixed`` ones), then the pose of every camera
    relative to ``reference`` (default: the first camera). With more than two cameras, the
    chained pairwise poses are then refined together (:func:`rigkit.calib.bundle.bundle_adjust`).

    pairing: camera -> (view key -> pairing key); views with equal pairing keys were taken at
    the same moment. min_corners: the fewest corners a view needs to count (default 6).
    multiview: score the rig on the moments several cameras saw, in sample and by 2-fold
    cross-validation over the moments (``Calibration.multiview``, see :func:`score_multiview`).
    """
    fixed = dict(fixed or {})
    names = list(views)
    reference = reference or names[0]
    if reference not in views:
        raise RigkitError(f"--reference {reference} is not one of the cameras ({', '.join(names)})")
    for n in fixed:
        if n not in views:
            raise RigkitError(f"--fix-intrinsics names {n!r}, which is not one of the cameras")
    if min_corners is None:
        min_corners = 6
    intr, cross = {}, {}
    for n, v in views.items():
        if n in fixed:
            intr[n] = fixed_intrinsics(n, _fit_size(n, fixed[n], v.size), v.detections, min_corners)
        else:
            intr[n] = calibrate_intrinsics(
                n, v.detections, v.size, model, min_corners, min_views, reject
            )
        cam = intr[n].camera
        log.info(
            f"camera {n}: {'given' if intr[n].fixed else 'solved from its own views'} (before "
            f"any joint refinement) fx {cam.fx:.2f} fy {cam.fy:.2f}"
            f" cx {cam.cx:.2f} cy {cam.cy:.2f}, RMS {intr[n].rms:.3f} px over "
            f"{len(intr[n].used)} views"
        )
        if cross_validation:
            cross[n] = cross_validate(n, intr[n], v.detections, model, min_corners)
    # pose estimation runs on pairing keys, over the views each camera kept
    by_pair = {
        n: {
            pairing[n][k]: d
            for k, d in _clean(views[n].detections, intr[n]).items()
            if k in pairing[n]
        }
        for n in names
    }
    cams = {n: intr[n].camera for n in names}
    pairs: list[PairResult] = []
    if len(names) > 1:
        edges, _ = spanning_tree(by_pair, reference, min_corners)
        for p, c in edges:
            ref = refine and p not in fixed and c not in fixed
            pairs.append(
                calibrate_pair(
                    p, c, cams[p], cams[c], by_pair[p], by_pair[c], model, ref, min_corners
                )
            )
        joint = [pr for pr in pairs if pr.joint]
        if len(names) == 2 and joint:
            cams[pairs[0].parent], cams[pairs[0].child] = joint[0].cam_parent, joint[0].cam_child
        elif joint:
            # several pairs refine the same camera differently; keep each child's refinement and
            # re-solve every pose with the final intrinsics, so that the rig file is consistent
            was_joint = [pr.joint for pr in pairs]
            for pr in joint:
                cams[pr.child] = pr.cam_child
            pairs = [
                calibrate_pair(
                    pr.parent,
                    pr.child,
                    cams[pr.parent],
                    cams[pr.child],
                    by_pair[pr.parent],
                    by_pair[pr.child],
                    model,
                    False,
                    min_corners,
                )
                for pr in pairs
            ]
            for pr, j in zip(pairs, was_joint, strict=True):
                pr.joint = j
    poses = chain({(pr.parent, pr.child): (pr.R, pr.t) for pr in pairs}, reference)
    bundle = None
    if len(names) > 2 and bundle_adjustment:
        bundle = bundle_adjust(cams, by_pair, poses, reference, min_corners)
        if bundle is not None:
            log.info(
                f"bundle adjustment of all poses over {bundle.frames} moments: RMS "
                f"{bundle.rms_before:.3f} -> {bundle.rms_after:.3f} px"
            )
            poses = bundle.poses
    extra = {
        "calibration": {
            "board": board.to_dict(),
            "model": model,
            "rms_px": {n: round(intr[n].rms, 4) for n in names},
            "stereo_rms_px": {f"{pr.parent}-{pr.child}": round(float(pr.rms), 4) for pr in pairs},
        }
    }
    if bundle is not None:
        extra["calibration"]["bundle_rms_px"] = round(bundle.rms_after, 4)
    rig = Rig({n: cams[n] for n in names}, {n: poses[n] for n in names}, reference, extra)
    cal = Calibration(rig, board, views, intr, pairs, cross, model, pairing, bundle)
    if multiview and len(names) > 1:
        options = dict(
            reference=reference, fixed=fixed, model=model, min_corners=min_corners,
            min_views=min_views, reject=reject, refine=refine,
            bundle_adjustment=bundle_adjustment,
        )  # fmt: skip
        cal.multiview = score_multiview(cal, options)
        mv = cal.multiview
        extra["calibration"]["multiview_rms_px"] = round(mv["in_sample"]["rms_px"], 4)
        if "rms_px" in mv["held_out"]:
            extra["calibration"]["multiview_rms_held_out_px"] = round(mv["held_out"]["rms_px"], 4)
    return cal


def paired_detections(
    views: dict[str, CameraViews], pairing: dict[str, dict[str, str]]
) -> dict[str, dict[str, Detection]]:
    """camera -> pairing key -> Detection, for every detected view that has a pairing key."""
    return {
        n: {pairing[n][k]: d for k, d in v.detections.items() if k in pairing.get(n, {})}
        for n, v in views.items()
    }


def _restrict(views: dict[str, CameraViews], pairing, keys: set[str]):
    """The views (and pairing) of the moments in ``keys`` only."""
    sub_views, sub_pair = {}, {}
    for n, v in views.items():
        ks = [k for k in v.detections if pairing[n].get(k) in keys]
        sub_views[n] = CameraViews(n, v.size, {k: v.detections[k] for k in ks}, len(ks))
        sub_pair[n] = {k: pairing[n][k] for k in ks}
    return sub_views, sub_pair


def holdout_score(
    board: BoardSpec,
    views: dict[str, CameraViews],
    pairing: dict[str, dict[str, str]],
    options: dict,
    calibrate=None,
) -> MultiviewScore:
    """2-fold cross-validation over the moments: calibrate on the even moments and score the
    odd ones with :func:`rigkit.calib.multiview.multiview_score`, then the reverse; the two
    scores pooled. ``calibrate(board, views, pairing, **options)`` defaults to
    :func:`calibrate_views` (without its own scoring). Raises RigkitError when a half cannot be
    calibrated."""
    calibrate = calibrate or calibrate_views
    mc = options.get("min_corners") or 6
    dets = paired_detections(views, pairing)
    folds = fold_keys(shared_moments(dets, mc))
    score = MultiviewScore()
    for test in folds[::-1]:
        # a half calibrates from every view of its moments, including single-camera ones
        train_all = {k for d in dets.values() for k in d if k not in test}
        sub_views, sub_pair = _restrict(views, pairing, train_all)
        half = calibrate(
            board, sub_views, sub_pair, cross_validation=False, multiview=False, **options
        )
        score = score + multiview_score(half.rig.cameras, half.rig.poses, dets, test, mc)
    return score


def score_multiview(cal: Calibration, options: dict) -> dict:
    """The multi-view RMS of a calibration in sample and held out (2-fold over moments), for
    the report: {"in_sample": {...}, "held_out": {...} or {"skipped": why}}."""
    mc = options.get("min_corners") or 6
    dets = paired_detections(cal.views, cal.pairing)
    inside = multiview_score(cal.rig.cameras, cal.rig.poses, dets, None, mc)
    out = {"in_sample": inside.to_dict()}
    if len(inside.moments) < 4:
        out["held_out"] = {"skipped": f"only {len(inside.moments)} moments seen by two cameras"}
        return out
    try:
        out["held_out"] = holdout_score(cal.board, cal.views, cal.pairing, options).to_dict()
    except RigkitError as exc:
        out["held_out"] = {"skipped": f"a half of the moments could not be calibrated ({exc})"}
    return out
