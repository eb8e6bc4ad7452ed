"""The calibration report: a JSON file for programs, a text summary and a coverage PNG for people.

Coverage: the image is cut into a grid; a cell is covered when a corner of a used view fell in
it. Distortion is only measured where corners were seen, so uncovered edges get a warning.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__, viz
from .extrinsics import rotation_angle_deg
from .pipeline import Calibration, _clean

GRID = (8, 6)  # coverage cells across and down
EDGE = 0.1  # the outer 10% of each side counts as "the edge"
# Two half-data models differ by about twice the uncertainty of the full model; warn when they
# disagree by more than 2 px over 5% of the image (the full model is then off by ~1 px there).
CROSS_WARN_PX = 2.0
# warn when the held-out multi-view RMS is this many times the in-sample one
OVERFIT_RATIO = 1.5


def coverage(corners: np.ndarray, size: tuple[int, int], grid=GRID) -> dict:
    """Where in the image corners were seen. corners: (N, 2) px; size: (width, height).

    Returns counts per cell (rows x cols), the covered fraction of cells, and for each edge
    (left, right, top, bottom) whether any corner lies in its outer 10% strip."""
    w, h = size
    gx, gy = grid
    counts = np.zeros((gy, gx), int)
    if len(corners):
        cx = np.clip((corners[:, 0] / w * gx).astype(int), 0, gx - 1)
        cy = np.clip((corners[:, 1] / h * gy).astype(int), 0, gy - 1)
        np.add.at(counts, (cy, cx), 1)
    x = corners[:, 0] if len(corners) else np.zeros(0)
    y = corners[:, 1] if len(corners) else np.zeros(0)
    edges = {
        "left": bool(np.any(x < EDGE * w)),
        "right": bool(np.any(x > (1 - EDGE) * w)),
        "top": bool(np.any(y < EDGE * h)),
        "bottom": bool(np.any(y > (1 - EDGE) * h)),
    }
    return {
        "grid": [gx, gy],
        "cells": counts.tolist(),
        "covered_fraction": float(np.mean(counts > 0)),
        "edges_covered": edges,
    }


def _used_corners(cal: Calibration, name: str) -> np.ndarray:
    dets = _clean(cal.views[name].detections, cal.intrinsics[name])
    return np.concatenate([d.corners for d in dets.values()]) if dets else np.zeros((0, 2))


def report_dict(cal: Calibration) -> dict:
    """Everything the report holds, as plain JSON types."""
    warnings = []
    cams = {}
    for n, v in cal.views.items():
        it = cal.intrinsics[n]
        cov = coverage(_used_corners(cal, n), v.size)
        missing = [e for e, ok in cov["edges_covered"].items() if not ok]
        if missing:
            warnings.append(
                f"camera {n}: no corner was seen near the {', '.join(missing)} edge(s); the "
                "distortion there is extrapolated, so capture views with the board near them"
            )
        cross = cal.cross.get(n, {})
        if cross.get("p95_px", 0) > CROSS_WARN_PX:
            warnings.append(
                f"camera {n}: calibrations on two halves of the views disagree by more than "
                f"{cross['p95_px']:.1f} px over 5% of the image (up to {cross['max_px']:.1f} px); "
                "add views, especially near the edges and tilted"
            )
        if it.rms > 1.0:
            warnings.append(f"camera {n}: the RMS is {it.rms:.2f} px; a good calibration is < 0.5")
        cams[n] = {
            **cal.rig[n].to_dict(),  # final intrinsics (after any joint refinement)
            "fixed_intrinsics": it.fixed,
            "refined_jointly": cal.rig[n] != it.camera,
            "rms_px": it.rms,
            "frames": v.n_frames,
            "frames_with_board": len(v.detections),
            "frames_without_board": v.missed,
            "views_used": it.used,
            "per_view_rms_px": it.per_view,
            "rejected_views": it.rejected,
            "rejected_corners": it.rejected_corners,
            "std": it.std,
            "coverage": cov,
            "cross_validation": cross,
        }
    pairs = [
        {
            "parent": p.parent,
            "child": p.child,
            "views": len(p.views),
            "stereo_rms_px": float(p.rms),
            "stereo_rms_fixed_intrinsics_px": float(p.rms_fixed),
            "joint_refinement": p.joint,
            "baseline_m": p.baseline,
            "rotation_deg": p.angle_deg,
            "per_view_rms_px": p.per_view,
            "rejected_views": p.rejected,
        }
        for p in cal.pairs
    ]
    rig = cal.rig
    poses = {
        n: {
            "baseline_to_reference_m": rig.baseline(rig.reference, n),
            "rotation_to_reference_deg": rotation_angle_deg(rig.poses[n][0]),
        }
        for n in rig.cameras
        if n != rig.reference
    }
    b = cal.bundle
    bundle = (
        {"frames": b.frames, "observations": b.observations, "rms_before_px": b.rms_before,
         "rms_after_px": b.rms_after}
        if b is not None
        else None
    )  # fmt: skip
    mv = cal.multiview
    if mv and "rms_px" in mv.get("held_out", {}):
        ins, out = mv["in_sample"]["rms_px"], mv["held_out"]["rms_px"]
        if out > OVERFIT_RATIO * ins and out > 0.5:
            warnings.append(
                f"the multi-view RMS on moments the calibration did not see is {out:.2f} px "
                f"against {ins:.2f} px on those it saw: the poses or intrinsics fit these "
                "moments only; capture more moments that several cameras see, over more of "
                "each image"
            )
    return {
        "rigkit_version": __version__,
        "multiview": mv,
        "board": cal.board.to_dict(),
        "distortion_model": cal.model,
        "reference": rig.reference,
        "cameras": cams,
        "pairs": pairs,
        "poses": poses,
        "bundle_adjustment": bundle,
        "warnings": warnings,
    }


def summary_text(rep: dict) -> str:
    """The report as a few lines for the terminal, the multi-view RMS first."""
    lines = multiview_lines(rep.get("multiview"))
    for n, c in rep["cameras"].items():
        K = np.array(c["K"])
        std = c["std"]

        def pm(key, val, std=std):
            return f"{val:.2f}" + (f" ±{std[key]:.2f}" if key in std else "")

        lines.append(
            f"{n} ({c['width']}x{c['height']}{', given' if c['fixed_intrinsics'] else ''}), "
            f"{'after the joint refinement' if c.get('refined_jointly') else 'final'}: "
            f"fx {pm('fx', K[0, 0])}  fy {pm('fy', K[1, 1])}  cx {pm('cx', K[0, 2])}  "
            f"cy {pm('cy', K[1, 2])}  dist [{', '.join(f'{d:.4f}' for d in c['dist'])}]"
        )
        cv = c["cross_validation"]
        cross = (
            f"cross-validation: halves differ by {cv['median_px']:.2f} px median, "
            f"{cv['p95_px']:.2f} p95, {cv['max_px']:.2f} max"
            if "max_px" in cv
            else f"cross-validation skipped ({cv.get('skipped', 'off')})"
        )
        lines.append(
            f"  RMS {c['rms_px']:.3f} px over {len(c['views_used'])} views "
            f"({c['frames_with_board']} of {c['frames']} frames show the board, "
            f"{len(c['rejected_views'])} rejected); coverage "
            f"{c['coverage']['covered_fraction']:.0%} of the image; {cross}"
        )
        few = [k for k, why in c["rejected_views"].items() if why.startswith("too few corners")]
        if few:
            shown = ", ".join(few[:8]) + (", ..." if len(few) > 8 else "")
            lines.append(f"  rejected {len(few)} views with too few corners: {shown}")
        for k, why in c["rejected_views"].items():
            if k not in few:
                lines.append(f"  rejected view {k}: {why}")
    for p in rep["pairs"]:
        lines.append(
            f"{p['parent']} -> {p['child']}: baseline {p['baseline_m'] * 1000:.1f} mm, rotation "
            f"{p['rotation_deg']:.2f} deg, stereo RMS {p['stereo_rms_px']:.3f} px over "
            f"{p['views']} common views{' (joint refinement)' if p['joint_refinement'] else ''}"
        )
    b = rep.get("bundle_adjustment")
    if b:
        lines.append(
            f"all poses refined together over {b['frames']} moments ({b['observations']} views): "
            f"RMS {b['rms_before_px']:.3f} -> {b['rms_after_px']:.3f} px"
        )
    for n, p in rep["poses"].items():
        if len(rep["poses"]) > 1:
            lines.append(
                f"{rep['reference']} -> {n} in the rig: baseline "
                f"{p['baseline_to_reference_m'] * 1000:.1f} mm, rotation "
                f"{p['rotation_to_reference_deg']:.2f} deg"
            )
    for w in rep["warnings"]:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def multiview_lines(mv: dict | None) -> list[str]:
    """The headline: the multi-view RMS overall and per camera, in sample and held out."""
    if not mv:
        return []
    ins, out = mv["in_sample"], mv["held_out"]
    held = "rms_px" in out
    head = (
        f"multi-view RMS {ins['rms_px']:.3f} px over {ins['moments']} moments seen by two or "
        "more cameras (one rigid board pose per moment, calibration fixed); "
        + (
            f"held out (2-fold over moments): {out['rms_px']:.3f} px"
            if held
            else f"held-out score skipped: {out['skipped']}"
        )
    )
    per = ", ".join(
        f"{n} {r:.3f}" + (f" ({out['per_camera_rms_px'].get(n, float('nan')):.3f})" if held else "")
        for n, r in ins["per_camera_rms_px"].items()
    )
    lines = [head, f"  per camera{' (held out)' if held else ''}: {per}"]
    cands = mv.get("candidates", {})
    if len(cands) > 1:
        both = all("held_out_contiguous_rms_px" in c for c in cands.values())
        scored = ", ".join(
            f"{lb} {c['held_out_rms_px']:.3f}"
            + (f" / {c['held_out_contiguous_rms_px']:.3f}" if both else "")
            for lb, c in cands.items()
            if "held_out_rms_px" in c
        )
        split = "alternating / contiguous halves" if both else "alternating halves"
        lines.append(
            f"  intrinsics: {mv['choice']}"
            + (
                f", chosen by the held-out multi-view RMS over {split} of the moments ({scored} px)"
                if scored
                else ""
            )
        )
    return lines


def coverage_image(cal: Calibration, rep: dict, height: int = 360) -> np.ndarray:
    """The coverage picture of ``cal`` (drawn by ``rigkit.viz.coverage_image``). H x W x 3
    uint8 BGR."""
    return viz.coverage_image(cal.views, rep, EDGE, height)


def write_report(cal: Calibration, path) -> tuple[Path, Path, dict]:
    """Write ``path`` (JSON) and the coverage PNG beside it (same stem, .png), atomically.
    Returns (json path, png path, report dict)."""
    from ..io import atomic_write_text, write_image

    path = Path(path)
    rep = report_dict(cal)
    atomic_write_text(path, json.dumps(rep, indent=1) + "\n")
    png = path.with_suffix(".png")
    write_image(png, coverage_image(cal, rep))
    return path, png, rep
