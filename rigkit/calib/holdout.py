"""Choosing a calibration by its multi-view RMS on moments it did not see.

The 2-fold cross-validation over moments (:func:`rigkit.calib.multiview.fold_keys`): the whole
calibration runs on the even moments and scores the odd ones, then the reverse, and the two
scores pool. Each half yields every candidate (per-camera intrinsics, and those refined in the
bundle adjustment with each prior weight), so one pair of half-calibrations scores them all.
The choice also runs a second split, contiguous halves (the first half of the moments against
the second): at a few frames per second, alternating moments are near-duplicates of each
other, and on caliscope's session the alternating split alone chose the unregularised joint
fit, which moved cam1's cy by 223 px. The candidate with the lowest held-out RMS over both
splits pooled is chosen, and the full-data calibration takes its cameras and poses. Its
alternating-split figure is the one reported (the report lists every candidate's figures).
"""

from __future__ import annotations

import logging

from ..errors import RigkitError
from ..rig import Rig
from .detect import CameraViews, Detection
from .multiview import MultiviewScore, block_keys, fold_keys, multiview_score, shared_moments
from .solve import fixed_intrinsics

log = logging.getLogger("rigkit.calib")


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


def holdout_scores(
    board, views, pairing, options: dict, calibrate, split=fold_keys
) -> dict[str, MultiviewScore]:
    """2-fold cross-validation over the moments: calibrate on the even moments and score the
    odd ones with :func:`rigkit.calib.multiview.multiview_score`, then the reverse; the two
    scores pooled, for every candidate the half-calibrations yield (label -> score).
    ``calibrate(board, views, pairing, **options)`` is :func:`rigkit.calib.calibrate_views`;
    ``split`` cuts the moments in two (:func:`rigkit.calib.multiview.block_keys`: contiguous
    halves). Raises RigkitError when a half cannot be calibrated."""
    mc = options.get("min_corners") or 6
    dets = paired_detections(views, pairing)
    folds = split(shared_moments(dets, mc))
    scores: dict[str, MultiviewScore] = {}
    for test in folds[::-1]:
        # a half calibrates from every view of its moments, including single-camera ones
        train_all = {k for d in dets.values() for k in d if k not in test}
        sub_views, sub_pair = _restrict(views, pairing, train_all)
        half = calibrate(
            board, sub_views, sub_pair, cross_validation=False, multiview=False, **options
        )
        for label, (cams, poses) in half.candidates.items():
            s = multiview_score(cams, poses, dets, test, mc)
            scores[label] = scores[label] + s if label in scores else s
    return scores


def choose_candidate(cal, options: dict, calibrate) -> None:
    """Score ``cal`` (a :class:`rigkit.calib.pipeline.Calibration`) in sample and held out,
    choose its candidate with the lowest held-out multi-view RMS, and set ``cal.rig``,
    ``cal.choice`` and ``cal.multiview`` (for the report: {"in_sample", "held_out",
    "choice", "candidates": label -> {"in_sample_rms_px", "held_out_rms_px"}})."""
    mc = options.get("min_corners") or 6
    dets = paired_detections(cal.views, cal.pairing)
    cands = cal.candidates or {"per-camera": (cal.rig.cameras, cal.rig.poses)}
    inside = {lb: multiview_score(c, p, dets, None, mc) for lb, (c, p) in cands.items()}
    n_moments = len(inside["per-camera"].moments)
    held, block, why = {}, {}, None
    if n_moments < 4:
        why = f"only {n_moments} moments seen by two cameras"
    else:
        try:
            held = holdout_scores(cal.board, cal.views, cal.pairing, options, calibrate)
        except RigkitError as exc:
            why = f"a half of the moments could not be calibrated ({exc})"
        if held and len(cands) > 1:
            try:
                block = holdout_scores(
                    cal.board, cal.views, cal.pairing, options, calibrate, block_keys
                )
            except RigkitError as exc:
                log.info(f"the contiguous halves of the moments could not be calibrated ({exc})")
    scored = [lb for lb in cands if lb in held]
    # alternating moments a few frames apart are near-duplicates of each other, which flatters
    # a fit that bends the intrinsics to the moments: the choice also scores contiguous halves
    # (the first half of the session against the second), pooled with the alternating ones
    choose = {lb: (held[lb] + block[lb]).rms if lb in block else held[lb].rms for lb in scored}
    choice = min(scored, key=choose.get) if scored else "per-camera"
    cams, poses = cands[choice]
    r = cal.rig
    cal.rig = Rig(
        {n: cams[n] for n in r.cameras}, {n: poses[n] for n in r.cameras}, r.reference, r.extra
    )
    cal.choice = choice
    cal.multiview = {
        "in_sample": inside[choice].to_dict(),
        "held_out": held[choice].to_dict() if choice in held else {"skipped": why},
        "choice": choice,
        "candidates": {
            lb: {
                "in_sample_rms_px": inside[lb].rms,
                **({"held_out_rms_px": held[lb].rms} if lb in held else {}),
                **({"held_out_contiguous_rms_px": block[lb].rms} if lb in block else {}),
                "fx": {n: c.fx for n, c in cands[lb][0].items()},
                # each camera's own views with a free board pose each: what single-view RMS
                # says about these intrinsics
                "single_view_rms_px": {
                    n: fixed_intrinsics(n, c, cal.views[n].detections, mc).rms
                    for n, c in cands[lb][0].items()
                },
            }
            for lb in cands
        },
    }
    if len(cands) > 1:
        log.info(
            f"intrinsics: {choice} chosen by the held-out multi-view RMS ("
            + ("alternating and contiguous halves pooled: " if block else "alternating halves: ")
            + ", ".join(f"{lb} {choose[lb]:.3f} px" for lb in scored)
            + ")"
        )
