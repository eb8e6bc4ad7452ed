"""``stereo_frames``: classical stereo over image pairs (files or folders) of two rig cameras.

The stage behind ``rigkit stereo``: rectification once per run, each pair matched, its
disparity / depth / point cloud / preview written atomically, and one record (the resolved
options and the rectified geometry) beside the outputs.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RigkitError, given_by
from ..io.decode import DEFAULT_MAX_PIXELS
from ..rig import Rig
from .batch import (
    BatchConfig,
    FrameJob,
    JobList,
    Outputs,
    Prepared,
    commit,
    config_hash,
    failed_row,
    file_digest,
    manifest_path,
    rig_fields,
    run_batch,
)
from .fit import _no_bar
from .outputs import CLOUD_EXTS, DEPTH_EXTS, check_outputs, output_path
from .record import record_path, to_plain, write_record

log = logging.getLogger("rigkit.stereo")

# the flag that names each output, for a failed write's sentence (batch.commit)
OUTPUT_FLAGS = {"disparity": "--out-disparity", "depth": "--out-depth", "cloud": "--out-cloud",
                "preview": "--preview"}  # fmt: skip


@dataclass
class StereoRun:
    """What ``stereo_frames`` did: every output file of the pairs done, the record's path and
    the record, the pairs that failed (``on_error="skip"``) or were resumed, the manifest."""

    written: Sequence[Path]  # the outputs of the pairs that are done (batch.Outputs)
    record_path: Path
    record: dict = field(default_factory=dict)
    pairs: int = 0
    skipped: dict = field(default_factory=dict)  # role -> stems it lacked (skip_missing)
    failed: list[str] = field(default_factory=list)  # stems of failed pairs (on_error="skip")
    resumed: int = 0  # pairs a manifest showed complete (resume=True), not redone
    manifest: Path | None = None
    reasons: dict = field(default_factory=dict)  # stem -> sentence, for the first failures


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
    on_error: str = "stop",
    resume: bool = False,
    executor=None,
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
    read, checked from each file's header (None: no limit). on_error, resume, executor: as
    in ``fit_frames`` (a pair with no valid disparity is a failed frame). Each pair's outputs
    are written together, one manifest row per pair. Returns a :class:`StereoRun`.
    """
    from .. import io
    from ..stereo import StereoPipeline

    if not any((out_disparity, out_depth, out_cloud, preview)):
        raise RigkitError(
            "give at least one of --out-disparity, --out-depth, --out-cloud, --preview"
        )
    rig_name = None if isinstance(rig, Rig) else str(rig)
    with given_by("--rig"):
        rig = rig if isinstance(rig, Rig) else Rig.load(rig)
    left_cam, right_cam = camera_names(rig, left_camera, right_camera)
    pipe = StereoPipeline(rig, left_cam, right_cam, rectified, preset, dict(options or {}))
    inputs = {}
    for role, spec in (("left", left), ("right", right)):
        with given_by(f"--{role}"):
            inputs[role] = io.scan_files(spec, io.images.IMAGE_EXTS)  # compact (io.pairing)
    pairing = io.pair_listings(inputs, skip_missing=skip_missing)
    frames = pairing.frames  # each pair's {role: Path} built when asked
    many = len(frames) > 1
    check_outputs(
        {"--out-disparity": (out_disparity, ".npy", (".npy", ".pfm")),
         "--out-depth": (out_depth, ".png", DEPTH_EXTS),
         "--out-cloud": (out_cloud, ".ply", CLOUD_EXTS),
         "--preview": (preview, ".png", None)},
        frames.stems if many else [frames[0]["left"].stem],
        many,
        {"--left": inputs["left"], "--right": inputs["right"]},
    )  # fmt: skip

    def job(i: int) -> FrameJob:
        fr = frames[i]
        stem = fr["left"].stem
        outs = stereo_outputs(stem, many, out_disparity, out_depth, out_cloud, preview)
        return FrameJob(stem, {"left": str(fr["left"]), "right": str(fr["right"])}, outs)

    jobs = JobList(len(frames), job)
    params = dict(
        rig=rig, left_camera=left_cam, right_camera=right_cam, rectified=bool(rectified),
        preset=preset, options=dict(options or {}), rectified_grid=bool(rectified_grid),
        out_depth_scale=out_depth_scale, max_pixels=max_pixels,
    )  # fmt: skip
    digest = config_hash(
        {
            "stage": "stereo",
            "conf": pipe.conf,
            "rig": rig_fields(rig),
            "rig_file": file_digest(rig_name),
            "outputs": {role: Path(p).suffix.lower() for role, p in jobs[0].outputs.items()},
            **{k: v for k, v in params.items() if k not in ("rig", "max_pixels", "options")},
        }
    )
    config = BatchConfig("stereo", params, digest)
    primary = next(s for s in (out_depth, out_disparity, out_cloud, preview) if s)
    manifest = manifest_path(primary, many)
    summary = run_batch(config, jobs, manifest, on_error, resume, progress, executor, pipe=pipe)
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
    first = next(p for r, p in jobs[0].outputs.items() if r != "depth_camera")  # one job
    path = write_record(record_path([Path(first)], many, "stereo"), record)
    written = Outputs(jobs, ("disparity", "depth", "cloud", "preview"), summary.failed)
    return StereoRun(
        written, path, to_plain(record), len(frames), pairing.missing, summary.failed,
        summary.resumed, summary.manifest, summary.reasons,
    )  # fmt: skip


def stereo_outputs(stem: str, many: bool, disparity, depth, cloud, preview) -> dict:
    """{role: path} of one pair: ``disparity``, ``depth`` with ``depth_camera`` (the grid's
    camera record beside it), ``cloud``, ``preview``, for those given."""
    from ..io.depth import depth_camera_path

    outs = {}
    if disparity:
        outs["disparity"] = str(output_path(disparity, stem, many, ".npy"))
    if depth:
        outs["depth"] = str(output_path(depth, stem, many, ".png"))
        outs["depth_camera"] = str(depth_camera_path(outs["depth"]))
    if cloud:
        outs["cloud"] = str(output_path(cloud, stem, many, ".ply"))
    if preview:
        outs["preview"] = str(output_path(preview, stem, many, ".png"))
    return outs


class StereoWorker:
    """The per-pair worker of ``stereo_frames`` (``batch.build_worker``): reads both images,
    matches them, and writes the pair's outputs together. config.params: rig, left_camera,
    right_camera, rectified, preset, options, rectified_grid, out_depth_scale, max_pixels.
    pipe: a StereoPipeline already built in this process (its rectification maps)."""

    def __init__(self, config: BatchConfig, pipe=None):
        from ..stereo import StereoPipeline

        p = self.params = config.params
        self.config = config
        self.pipe = pipe or StereoPipeline(
            p["rig"], p["left_camera"], p["right_camera"], p["rectified"], p["preset"],
            dict(p["options"]),
        )  # fmt: skip
        self.on_disk = depth_rig(p["rig"], p["left_camera"], self.pipe.rectification,
                                 p["rectified_grid"])  # fmt: skip

    def process(self, job: FrameJob, frame=None) -> dict:
        """Match and write one pair (``frame``: (left, right) arrays, else read); its row."""
        t0 = time.perf_counter()
        try:
            prep = self._prepare(job, frame, t0)
        except RigkitError as exc:
            return failed_row(job, self.config.digest, exc, t0)
        return commit(prep, self.config.digest, OUTPUT_FLAGS)

    def _prepare(self, job: FrameJob, frame, t0: float) -> Prepared:
        from .. import io
        from ..io.cloud import ply_writer
        from ..io.depth import _depth_rig, encode_depth, encode_disparity
        from ..io.images import encode_image
        from ..stereo import point_cloud

        p, outs, mp = self.params, job.outputs, self.params["max_pixels"]
        if frame is None:
            with given_by("--left"):
                left = io.read_image(job.inputs["left"], max_pixels=mp)
            with given_by("--right"):
                frame = (left, io.read_image(job.inputs["right"], max_pixels=mp))
        image, right = frame
        rig, names = p["rig"], (p["left_camera"], p["right_camera"])
        for role, img, cam in zip(("left", "right"), frame, names, strict=True):
            w, h = rig[cam].size
            if img.shape[:2] != (h, w):
                raise RigkitError(
                    f"--{role} {job.inputs[role]} is {img.shape[1]}x{img.shape[0]} but the "
                    f"rig's camera {cam} is {w}x{h}; give images at the calibrated resolution"
                )
        res = self.pipe.process(image, right)
        if not np.isfinite(res.disparity).any():
            raise RigkitError(
                f"stereo found no valid disparity between {Path(job.inputs['left']).name} and "
                f"{Path(job.inputs['right']).name} (a blank or textureless pair, or --near / "
                "--far miss the scene), so nothing was written for it"
            )
        depth = res.depth if p["rectified_grid"] else res.rect.to_left_grid(res.depth)
        writes = []
        if "disparity" in outs:
            d = outs["disparity"]
            writes.append((d, lambda t: t.write_bytes(encode_disparity(d, res.disparity))))
        if "depth" in outs:
            z, scale = outs["depth"], p["out_depth_scale"]
            cam = _depth_rig(self.on_disk, depth.shape)
            writes.append((z, lambda t: t.write_bytes(encode_depth(z, depth, scale))))
            writes.append((outs["depth_camera"], lambda t: t.write_text(cam.to_yaml())))
        if "cloud" in outs:
            pts, cols = point_cloud(res.disparity, res.rect.Q, res.left_rect, res.rect.R_left)
            writes.append((outs["cloud"], ply_writer(pts, cols)))
        if "preview" in outs:
            shown = res.left_rect if p["rectified_grid"] else image
            pic = stereo_preview(p["left_camera"], shown, depth, p["rectified_grid"])
            writes.append((outs["preview"], lambda t: t.write_bytes(encode_image(t, pic))))
        coverage = float(np.isfinite(depth).mean())
        log.debug("%s: %.1f%% of pixels have depth, %.0f ms", job.stem, 100 * coverage,
                  1000 * res.info["timings"]["total"])  # fmt: skip
        return Prepared(job, writes, {"coverage": round(coverage, 4)}, t0)
