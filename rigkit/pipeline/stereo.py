"""``stereo_frames``: classical stereo over image pairs (files or folders) of two rig cameras.

The stage behind ``rigkit stereo``: rectification once per run, each pair matched, its
disparity / depth / point cloud / preview written atomically, and one record (the resolved
options and the rectified geometry) beside the outputs.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RigkitError, given_by
from ..io.decode import DEFAULT_MAX_PIXELS
from ..rig import Rig
from .fit import _no_bar
from .outputs import CLOUD_EXTS, DEPTH_EXTS, check_outputs, output_path
from .record import record_path, to_plain, write_record

log = logging.getLogger("rigkit.stereo")


@dataclass
class StereoRun:
    """What ``stereo_frames`` wrote: every output file, the record's path and the record."""

    written: list[Path]
    record_path: Path
    record: dict = field(default_factory=dict)
    pairs: int = 0
    skipped: dict = field(default_factory=dict)  # role -> stems it lacked (skip_missing)


def camera_names(rig: Rig, left: str | None, right: str | None) -> tuple[str, str]:
    """Left defaults to 'left' if the rig has it, else the reference; right to 'right' or the
    only other camera."""
    names = list(rig.cameras)
    if left is not None and left not in names:
        raise RigkitError(
            f"--left-camera {left}: the rig has no camera of that name; it has {', '.join(names)}"
        )
    if left is None:
        left = "left" if "left" in names else rig.reference
    if right is None:
        others = [n for n in names if n != left]
        if "right" in others:
            right = "right"
        elif len(others) == 1:
            right = others[0]
        else:
            raise RigkitError(
                f"the rig has cameras {', '.join(names)}; name the second one with --right-camera"
            )
    for n, flag in ((left, "--left-camera"), (right, "--right-camera")):
        if n not in names:
            raise RigkitError(
                f"{flag} {n}: the rig has no camera of that name; it has {', '.join(names)}"
            )
    if left == right:
        raise RigkitError("--left-camera and --right-camera must differ")
    return left, right


def depth_rig(rig: Rig, left: str, rect, rectified_grid: bool) -> Rig:
    """The rig file written beside each depth map: its reference camera is the grid the map
    lies on. The rectified grid is a pinhole camera of its own (K of the rectified view, no
    distortion), rotated from the left camera by R_left; the left camera is listed with that
    pose so the record says how the two relate."""
    from ..camera import Camera

    if not rectified_grid or rect.is_identity:
        return Rig({left: rig[left]})
    name = f"{left}_rectified"
    w, h = rect.size
    cams = {name: Camera(w, h, rect.K.copy(), []), left: rig[left]}
    # X_rect = R_left @ X_left, so X_left = R_left^T @ X_rect
    return Rig(cams, {left: (rect.R_left.T.copy(), [0.0, 0.0, 0.0])}, reference=name)


def stereo_preview(label: str, shown, depth, rectified_grid: bool):
    """The image beside its depth, with the depth's colour bar (m): H x W x 3 uint8."""
    from .. import viz

    near, far = viz.depth_range(depth)
    grid = "rectified grid" if rectified_grid else "left camera's grid"
    tiles = [(f"{label} image", shown), (f"depth ({grid})", viz.colorize_depth(depth, near, far))]
    return viz.with_key(
        viz.figure_grid([tiles], tile_height=shown.shape[0]),
        [lambda w, a=near, b=far: viz.depth_colorbar(a, b, w)],
    )


def stereo_frames(
    rig,
    left,
    right,
    *,
    left_camera: str | None = None,
    right_camera: str | None = None,
    rectified: bool = False,
    rectified_grid: bool = False,
    preset: str = "balanced",
    options: dict | None = None,
    out_disparity=None,
    out_depth=None,
    out_cloud=None,
    preview=None,
    out_depth_scale: float = 0.001,
    skip_missing: bool = False,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    progress=_no_bar,
) -> StereoRun:
    """Depth for the left camera of each stereo pair.

    rig: a rig file or a Rig holding both cameras; left / right: images (a file, a folder or
    a glob each; pairs by file stem); left_camera / right_camera: their names in the rig (see
    :func:`camera_names`). rectified: the input is already rectified. rectified_grid: write
    depth and preview on the rectified left grid instead of the left camera's pixels.
    preset / options: ``rigkit.stereo.resolve_conf``. out_disparity (.npy / .pfm), out_depth
    (.png 16-bit in units of ``out_depth_scale`` metres, or .npy metres), out_cloud (.ply),
    preview (.png): a file or a folder each, at least one. skip_missing: leave out pairs that
    one side lacks (``StereoRun.skipped``) instead of refusing. max_pixels: the largest image
    read, checked from each file's header (None: no limit). Returns a :class:`StereoRun`.
    """
    from .. import io
    from ..io.cloud import write_ply
    from ..stereo import StereoPipeline, point_cloud

    if not any((out_disparity, out_depth, out_cloud, preview)):
        raise RigkitError(
            "give at least one of --out-disparity, --out-depth, --out-cloud, --preview"
        )
    rig_name = None if isinstance(rig, Rig) else str(rig)
    with given_by("--rig"):
        rig = rig if isinstance(rig, Rig) else Rig.load(rig)
    left_cam, right_cam = camera_names(rig, left_camera, right_camera)
    pipe = StereoPipeline(rig, left_cam, right_cam, rectified, preset, dict(options or {}))
    on_disk = depth_rig(rig, left_cam, pipe.rectification, rectified_grid)
    inputs = {}
    for role, spec in (("left", left), ("right", right)):
        with given_by(f"--{role}"):
            inputs[role] = io.list_files(spec, io.images.IMAGE_EXTS)
    pairing = io.pair_frames(inputs, skip_missing=skip_missing)
    frames = pairing.frames
    many = len(frames) > 1
    check_outputs(
        {"--out-disparity": (out_disparity, ".npy", (".npy", ".pfm")),
         "--out-depth": (out_depth, ".png", DEPTH_EXTS),
         "--out-cloud": (out_cloud, ".ply", CLOUD_EXTS),
         "--preview": (preview, ".png", None)},
        [fr["left"].stem for fr in frames],
        many,
        {"--left": [fr["left"] for fr in frames], "--right": [fr["right"] for fr in frames]},
    )  # fmt: skip
    written = []
    for fr in progress(frames, desc=f"stereo {preset}"):
        stem = fr["left"].stem
        with given_by("--left"):
            image = io.read_image(fr["left"], max_pixels=max_pixels)
        with given_by("--right"):
            right_image = io.read_image(fr["right"], max_pixels=max_pixels)
        for role, img, cam in (("left", image, left_cam), ("right", right_image, right_cam)):
            w, h = rig[cam].size
            if img.shape[:2] != (h, w):
                raise RigkitError(
                    f"--{role} {fr[role]} is {img.shape[1]}x{img.shape[0]} but the rig's "
                    f"camera {cam} is {w}x{h}; give images at the calibrated resolution"
                )
        res = pipe.process(image, right_image)
        if out_disparity:
            path = output_path(out_disparity, stem, many, ".npy")
            written.append(io.write_disparity(path, res.disparity))
        depth = res.depth if rectified_grid else res.rect.to_left_grid(res.depth)
        if out_depth:
            path = output_path(out_depth, stem, many, ".png")
            written.append(io.write_depth(path, depth, out_depth_scale, camera=on_disk))
        if out_cloud:
            pts, cols = point_cloud(res.disparity, res.rect.Q, res.left_rect, res.rect.R_left)
            written.append(write_ply(output_path(out_cloud, stem, many, ".ply"), pts, cols))
        if preview:
            shown = res.left_rect if rectified_grid else image
            pic = stereo_preview(left_cam, shown, depth, rectified_grid)
            written.append(io.write_image(output_path(preview, stem, many, ".png"), pic))
        log.debug(
            "%s: %.1f%% of pixels have depth, %.0f ms",
            stem,
            100 * np.isfinite(depth).mean(),
            1000 * res.info["timings"]["total"],
        )
    rect = pipe.rectification
    record = {
        "preset": preset,
        "rig": rig_name,
        "left_camera": left_cam,
        "right_camera": right_cam,
        "rectified_input": bool(rectified),
        "depth_grid": "rectified left" if rectified_grid else "left camera",
        "frames": len(frames),
        "skipped": pairing.missing,
        "conf": pipe.conf,
        "rectified_camera": {
            "width": rect.size[0],
            "height": rect.size[1],
            "K": rect.K,
            "R_left": rect.R_left,
            "Q": rect.Q,
            "baseline_m": rect.baseline,
            "doffs_px": rect.doffs,
        },
        "out_depth_scale": out_depth_scale,
    }
    path = write_record(record_path(written, many, "stereo"), record)
    return StereoRun(written, path, to_plain(record), len(frames), pairing.missing)
