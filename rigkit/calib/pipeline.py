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
from .bundle import BundleResult, bundle_adjust, intrinsics_information
from .detect import BoardDetector, CameraViews, Detection, detect_views, pair_keys, timestamp_keys
from .extrinsics import PairResult, calibrate_pair, chain, spanning_tree
from .holdout import choose_candidate, paired_detections

__all__ = ["Calibration", "calibrate_sources", "calibrate_views", "paired_detections"]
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
    # label -> (cameras, poses): the per-camera intrinsics and those refined in the bundle
    # adjustment (joint, regularised), among which the held-out multi-view RMS chooses
    candidates: dict | None = None
    choice: str = "per-camera"


# weights of the prior toward each camera's own intrinsics in the bundle adjustment, in units
# where 1 weighs the camera's own views and the multi-view residuals each by their own noise
# level; 0 is the unregularised joint fit
JOINT_WEIGHTS = (0.0, 0.1, 1.0)


def calibrate_sources(
    board: BoardSpec,
    sources: dict[str, str],
    reference: str | None = None,
    fixed: dict[str, Camera] | None = None,
    model: str = "k2p",
    every: int = 1,
    timestamps: str | None = None,
    progress=None,
    intrinsics_from: dict[str, str] | None = None,
    **options,
) -> Calibration:
    """Detect the board in each camera's images or video (name -> folder, glob or video) and
    calibrate. See :func:`calibrate_views` for the rest.

    intrinsics_from: camera -> a separate capture (folder, glob or video) for its intrinsics,
    as caliscope records one per camera; those intrinsics are solved from it and then held
    fixed for the rig."""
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
    fixed = dict(fixed or {})
    captures = {}
    for n, src in (intrinsics_from or {}).items():
        if n not in sources:
            raise RigkitError(f"--intrinsics-from names {n!r}, which is not one of the cameras")
        if n in fixed:
            raise RigkitError(f"camera {n} has both --fix-intrinsics and --intrinsics-from")
        v = detect_views(f"{n} (intrinsics)", src, detector, every, progress)
        if v.size != views[n].size:
            raise RigkitError(
                f"camera {n}: its intrinsic capture {src} is {v.size[0]}x{v.size[1]} but its "
                f"rig views are {views[n].size[0]}x{views[n].size[1]}"
            )
        it = calibrate_intrinsics(
            n, v.detections, v.size, model, options.get("min_corners") or 6,
            options.get("min_views", 4), options.get("reject", True),
        )  # fmt: skip
        log.info(
            f"camera {n}: intrinsics from {src}: fx {it.camera.fx:.2f} fy {it.camera.fy:.2f} "
            f"cx {it.camera.cx:.2f} cy {it.camera.cy:.2f}, RMS {it.rms:.3f} px over "
            f"{len(it.used)} views"
        )
        fixed[n] = it.camera
        captures[n] = {"source": str(src), "rms_px": it.rms, "views": len(it.used), "std": it.std}
    cal = calibrate_views(board, views, pairing, reference, fixed, model, **options)
    if captures:
        cal.rig.extra["calibration"]["intrinsics_from_captures"] = captures
    return cal


def intrinsic_sources(spec: str, names: list[str]) -> dict[str, str]:
    """The per-camera intrinsic captures in a folder laid out as caliscope's
    ``calibration/intrinsic/``: for each camera, a video or a folder named after its name or
    its cam_id (``cam_2.mp4``, ``cam2/``). Returns name -> source; raises when none is found."""
    from pathlib import Path

    from .caliscope import caliscope_ids
    from .detect import VIDEO_EXTS

    folder = Path(spec)
    if not folder.is_dir():
        raise RigkitError(f"--intrinsics-from {spec}: no such folder")
    out = {}
    for n, cid in caliscope_ids(names).items():
        for stem in (n, f"cam_{cid}", f"cam{cid}"):
            hits = [folder / (stem + e) for e in VIDEO_EXTS if (folder / (stem + e)).is_file()]
            if (folder / stem).is_dir():
                hits.append(folder / stem)
            if hits:
                out[n] = str(hits[0])
                break
    if not out:
        raise RigkitError(
            f"--intrinsics-from {spec}: the folder holds no video or folder named after a camera "
            f"({', '.join(names)}) or its cam_id (cam_0.mp4)"
        )
    return out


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
    joint_weights: tuple[float, ...] = JOINT_WEIGHTS,
) -> Calibration:
    """Intrinsics of every camera (or the given ``fixed`` ones), then the pose of every camera
    relative to ``reference`` (default: the first camera). With more than two cameras, the
    chained pairwise poses are then refined together (:func:`rigkit.calib.bundle.bundle_adjust`).

    pairing: camera -> (view key -> pairing key); views with equal pairing keys were taken at
    the same moment. min_corners: the fewest corners a view needs to count (default 6).
    multiview: score the rig on the moments several cameras saw, in sample and by 2-fold
    cross-validation over the moments (``Calibration.multiview``), and choose by the held-out
    score between the per-camera intrinsics and those refined in the bundle adjustment with
    each of ``joint_weights`` (``Calibration.choice``; see :mod:`rigkit.calib.holdout`).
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
    candidates = {"per-camera": (dict(cams), dict(poses))}
    free = [n for n in names if n not in fixed]
    if bundle is not None and free and joint_weights:
        # the prior in the units of the multi-view residuals: each camera's information about
        # its intrinsics at its own noise level, times the multi-view noise level
        var_mv = bundle.rms_after**2 / 2
        priors = {}
        for n in free:
            used = _clean(views[n].detections, intr[n])
            info = intrinsics_information(
                cams[n], [used[k] for k in intr[n].used], [intr[n].poses[k] for k in intr[n].used],
                model,
            )  # fmt: skip
            priors[n] = info * var_mv / max(intr[n].rms ** 2 / 2, 1e-6)
        for w in joint_weights:
            b = bundle_adjust(cams, by_pair, poses, reference, min_corners, priors, w, model)
            label = "joint" if w == 0 else f"regularised {w:g}"
            candidates[label] = (b.cams, b.poses)
            log.info(
                f"bundle adjustment with the intrinsics ({label}): multi-view RMS "
                f"{b.rms_after:.3f} px, fx " + ", ".join(f"{n} {b.cams[n].fx:.1f}" for n in free)
            )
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
    cal = Calibration(rig, board, views, intr, pairs, cross, model, pairing, bundle, None,
                      candidates)  # fmt: skip
    if multiview and len(names) > 1:
        options = dict(
            reference=reference, fixed=fixed, model=model, min_corners=min_corners,
            min_views=min_views, reject=reject, refine=refine,
            bundle_adjustment=bundle_adjustment, joint_weights=joint_weights,
        )  # fmt: skip
        choose_candidate(cal, options, calibrate_views)
        mv = cal.multiview
        extra["calibration"]["intrinsics_from"] = cal.choice
        extra["calibration"]["multiview_rms_px"] = round(mv["in_sample"]["rms_px"], 4)
        if "rms_px" in mv["held_out"]:
            extra["calibration"]["multiview_rms_held_out_px"] = round(mv["held_out"]["rms_px"], 4)
    return cal
