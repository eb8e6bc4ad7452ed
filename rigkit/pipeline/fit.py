"""``fit_frames``: a depth-fitting method over image / depth files or folders.

The stage behind ``rigkit fit --depth``: files pair by stem, each frame is read, checked and
fitted, its depth (and support codes, preview) written atomically, and one record of the
configuration goes beside the outputs. ``fit_recording`` (recording.py) is the same over a
RealSense recording; both share the per-frame writer here.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RigkitError, given_by
from ..io.decode import DEFAULT_MAX_PIXELS
from ..io.realsense_frames import MAX_DEPTH_M
from ..rig import Rig
from .batch import FrameJob, JobList, Outputs, manifest_path, run_batch
from .fit_worker import fit_config, fit_outputs, make_fitter
from .outputs import DEPTH_EXTS, check_outputs
from .record import record_path, to_plain, write_record

log = logging.getLogger("rigkit.fit")


def _no_bar(iterable, desc: str = "", total: int | None = None):
    return iterable


@dataclass
class FitRun:
    """What a fit stage did: the depth maps of its frames, the record's path and the record,
    the frames that failed (``on_error="skip"``) or were resumed, and the manifest."""

    written: Sequence[Path]  # the depth maps of the frames that are done (batch.Outputs)
    record_path: Path
    record: dict = field(default_factory=dict)
    inputs: int = 0  # mono frames given (fit_recording: some may find no recorded frame)
    skipped: dict = field(default_factory=dict)  # role -> stems it lacked (skip_missing)
    failed: list[str] = field(default_factory=list)  # stems of failed frames (on_error="skip")
    resumed: int = 0  # frames a manifest showed complete (resume=True), not redone
    manifest: Path | None = None  # manifest.jsonl (docs/formats.md)
    reasons: dict = field(default_factory=dict)  # stem -> sentence, for the first failures


def load_rig(rig, mono: str, realsense: str) -> tuple[Rig | None, Rig | None, str | None]:
    """(full rig, the fitter's pair, the rig file's name for the record) from a rig file path,
    a Rig, or None."""
    if rig is None:
        return None, None, None
    name = None
    if not isinstance(rig, Rig):
        name = str(rig)
        with given_by("--rig"):
            rig = Rig.load(rig)
    with given_by("--rig"):
        return rig, rig.pair(mono, realsense), name


def check_needs(fitter, rig, has_color: bool) -> None:
    """Refuse, before any work, a method that needs a rig or a colour image it lacks."""
    if rig is None and fitter.needs_rig:
        raise RigkitError(f"method '{fitter.name}' needs --rig (make one with 'rigkit calibrate')")
    if not has_color and fitter.needs_color:
        raise RigkitError(f"method '{fitter.name}' needs --color, the RealSense colour image")


def rig_source(fitter, routes: dict | None = None) -> dict:
    """For the record of ``auto``: where its rig came from (a self-calibration's summary, or
    why it was refused) and ``routes``, which outputs took which route ({route: [stems]}:
    "selfcal", "rig", or "feature robust (fallback)"; :func:`manifest_routes`)."""
    if getattr(fitter, "name", "") != "auto":
        return {}
    return {**_rig_source(fitter), **({"routes": routes} if routes is not None else {})}


def manifest_routes(manifest, stems) -> dict:
    """{route: [stems]} from the manifest rows of the frames ``stems`` (each frame's last row
    that names a route: ``auto``'s ``info["rig_source"]["source"]``, written by the worker)."""
    from .batch import read_manifest

    wanted, last = set(stems), {}
    if Path(manifest).is_file():
        for r in read_manifest(manifest):
            if r.get("frame") in wanted and "route" in r:
                last[r["frame"]] = r["route"]
    routes: dict = {}
    for stem in stems:
        if stem in last:
            routes.setdefault(last[stem], []).append(stem)
    return routes


def _rig_source(fitter) -> dict:
    cal = getattr(fitter, "calibration", None)
    if cal is None and getattr(fitter, "refused", None) is not None:
        from ..fit.auto import fallback_source

        return {"rig_source": fallback_source(fitter.conf["fallback"], fitter.refused)}
    if cal is None:
        return {"rig_source": "rig file"}
    return {"rig_source": to_plain(cal.summary()), "selfcal_rig": cal.rig.to_dict()}


def self_calibrate(fitter, frames, factory=None, intrinsics: dict | None = None) -> Rig | None:
    """``auto`` without a rig: self-calibrate ``fitter`` from ``frames`` [(mono, colour,
    depth)] with the RealSense intrinsics (``intrinsics["realsense"]``, else ``factory``: a
    recording's) and known mono ones if given. Returns the rig it found, or None when the
    self-calibration is refused and every frame falls back to ``feature`` (auto's
    ``fallback`` preset; said once on stderr, and in the record)."""
    known = intrinsics or {}
    rs_cam = known.get("realsense") or factory
    if rs_cam is None:
        raise RigkitError(
            "method 'auto' without --rig needs the RealSense intrinsics: --intrinsics "
            "realsense=FILE (a one-camera rig file, e.g. from 'rigkit realsense-info') or --bag"
        )
    for _, color, depth in frames:
        if color.shape[:2] != depth.shape or depth.shape[1::-1] != rs_cam.size:
            raise RigkitError(
                f"the RealSense frames are {depth.shape[1]}x{depth.shape[0]} (colour "
                f"{color.shape[1]}x{color.shape[0]}) but the RealSense intrinsics are for "
                f"{rs_cam.width}x{rs_cam.height}"
            )
    cal = fitter.calibrate(frames, rs_cam, known.get("mono"), fall_back=True)
    if cal is None:
        log.warning(
            "auto: the self-calibration from %d frame(s) was refused: %s; every frame falls back "
            "to feature %s (the record's rig_source and routes say so)",
            len(frames),
            fitter.refused.rstrip("."),
            fitter.conf["fallback"],
        )
        return None
    s = cal.sigma
    log.info(
        "auto: self-calibrated from %d frame(s): RMS %.2f px, 1-sigma rotation %.3f deg, "
        "translation %.2f mm, fx %.2f%%",
        cal.n_frames,
        cal.rms_px,
        s["rotation_deg"],
        s["translation_mm"],
        s["fx_pct"],
    )
    return cal.rig


def calibration_frames(fitter) -> int:
    """How many frames ``auto`` self-calibrates from (its ``frames`` option, at least 1)."""
    n = int(fitter.conf["frames"])
    if n < 1:
        raise RigkitError("--set frames=N needs N >= 1")
    return n


def fit_frames(
    method,
    image,
    depth,
    out,
    *,
    color=None,
    rig=None,
    mono: str = "mono",
    realsense: str = "realsense",
    options: dict | None = None,
    intrinsics: dict | None = None,
    depth_scale: float = 0.001,
    out_depth_scale: float = 0.001,
    max_depth: float | None = MAX_DEPTH_M,
    support=None,
    preview=None,
    skip_missing: bool = False,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    on_error: str = "stop",
    resume: bool = False,
    executor=None,
    progress=_no_bar,
) -> FitRun:
    """Fit depth for the mono camera from image / depth files, one frame or folders of them.

    method: a ``rigkit.fit.FITTERS`` name (built with ``options``) or a fitter. image, depth,
    color: a file, a folder or a glob each (mono images; RealSense depth aligned to its colour,
    .png in units of ``depth_scale`` metres or .npy / .pfm metres; RealSense colour images):
    frames pair by file stem. out: a depth file (.png 16-bit in units of ``out_depth_scale``
    metres, or .npy float32 metres) or a folder. rig: a rig file, a Rig or None; mono /
    realsense: the two cameras' names in it. intrinsics: {"realsense" | "mono": Camera} for
    ``auto`` without a rig. max_depth: metres beyond which depth is unknown. support / preview:
    where to write the support codes / a picture (a file or a folder), or None. progress:
    ``progress(iterable, desc=..., total=...)`` wraps each loop (a progress bar).
    skip_missing: leave out frames that one input lacks (``FitRun.skipped``) instead of
    refusing (``io.pair_frames``). max_pixels: the largest image read, checked from each file's
    header before it is decoded (None: no limit). on_error: "stop" (the first failed frame
    raises its RigkitError) or "skip" (it is named in ``FitRun.failed`` and the manifest, and
    the batch goes on). resume: skip the frames the manifest shows complete under the same
    configuration (``rigkit.pipeline.batch``). executor: ``executor(config, jobs) -> rows``
    runs the frames elsewhere (``batch.run_chunk`` on a cluster); None: here, in order.

    Writes each frame's outputs together, atomically, one manifest row per frame
    (``manifest.jsonl``) and the configuration record beside them; returns a :class:`FitRun`.
    Bad input raises RigkitError in one sentence, before any output. A frame that fails (a
    corrupt file, no valid depth, wrong sizes, a blank pair) leaves its old outputs as they
    were.
    """
    from .. import io
    from ..io.realsense_frames import limit_depth

    full_rig, rig, rig_name = load_rig(rig, mono, realsense)
    specs = {"image": (image, io.images.IMAGE_EXTS), "depth": (depth, io.depth.DEPTH_EXTS)}
    if color:
        specs["color"] = (color, io.images.IMAGE_EXTS)
    inputs = {}
    for role, (spec, exts) in specs.items():
        with given_by(f"--{role}"):
            inputs[role] = io.scan_files(spec, exts)  # compact: no Path per file
    fitter = make_fitter(method, options, max_depth)
    check_needs(fitter, rig, "color" in inputs)
    pairing = io.pair_listings(inputs, skip_missing=skip_missing)
    frames = pairing.frames  # each frame's {role: Path} built when asked

    def read(fr):
        with given_by("--image"):
            m = io.read_image(fr["image"], max_pixels=max_pixels)
        with given_by("--depth"):
            raw = io.read_depth(fr["depth"], scale=depth_scale, max_pixels=max_pixels)
        with given_by("--color"):
            c = io.read_image(fr["color"], max_pixels=max_pixels) if "color" in fr else None
        return m, c, limit_depth(raw, max_depth)

    if fitter.name == "auto" and rig is None:
        n = calibration_frames(fitter)
        if "color" not in inputs:  # every frame has every role
            raise RigkitError("method 'auto' needs --color, the RealSense colour image")
        calib = [read(fr) for fr in progress(frames[:n], desc="read frames for selfcal")]
        rig = self_calibrate(fitter, calib, None, intrinsics)
        if rig is None:  # refused: the fitter itself (which knows why) goes to the workers
            method = fitter
    many = len(frames) > 1
    stems = frames.stems if many else [frames[0]["image"].stem]
    check_outputs(
        {"--out": (out, ".png", DEPTH_EXTS), "--out-support": (support, ".png", None),
         "--preview": (preview, ".png", None)},
        stems,
        many,
        {f"--{k}": v for k, v in inputs.items()},
    )  # fmt: skip
    camera = rig is not None

    def job(i: int) -> FrameJob:
        fr = frames[i]
        stem = fr["image"].stem
        inputs = {role: str(path) for role, path in fr.items()}
        return FrameJob(stem, inputs, fit_outputs(stem, out, many, support, preview, camera))

    jobs = JobList(len(frames), job)  # built one at a time, as the batch runs them
    first = jobs[0]
    config = fit_config(
        fitter, method, options, rig, rig_name, first.outputs, mono_name=mono,
        depth_scale=depth_scale, out_depth_scale=out_depth_scale, max_depth=max_depth,
        max_pixels=max_pixels,
    )  # fmt: skip
    manifest = manifest_path(out, many)
    summary = run_batch(config, jobs, manifest, on_error, resume, progress, executor, fitter=fitter)
    routes = None
    if fitter.name == "auto":  # which route each frame took, from the manifest
        routes = manifest_routes(summary.manifest, [j.stem for j in jobs])
    record = {
        "method": fitter.name,
        "conf": fitter.conf,
        "rig": rig_name,
        "depth_scale": depth_scale,
        "out_depth_scale": out_depth_scale,
        "max_depth_m": max_depth,
        "frames": len(frames),
        "skipped": pairing.missing,
        **rig_source(fitter, routes),
    }
    path = write_record(record_path([Path(first.outputs["depth"])], many, "fit"), record)
    return FitRun(
        Outputs(jobs, ("depth",), summary.failed), path, to_plain(record), len(frames),
        pairing.missing, summary.failed, summary.resumed, summary.manifest, summary.reasons,
    )  # fmt: skip


def read_frames(
    image,
    color,
    depth,
    max_frames: int,
    depth_scale: float = 0.001,
    max_depth: float | None = MAX_DEPTH_M,
    progress=_no_bar,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The first ``max_frames`` frames [(mono, colour, depth)] of image / colour / depth files
    (a file, folder or glob each), one of each per frame, paired by stem: the input of a
    self-calibration (``rigkit selfcal``). Depth in float32 metres (NaN unknown)."""
    from .. import io
    from ..io.realsense_frames import limit_depth

    files = {}
    for role, spec, exts in (
        ("image", image, io.images.IMAGE_EXTS),
        ("color", color, io.images.IMAGE_EXTS),
        ("depth", depth, io.depth.DEPTH_EXTS),
    ):
        with given_by(f"--{role}"):
            files[role] = io.list_files(spec, exts)
    pairs = io.pair_frames(files).frames  # the pairing rules of every batch (io.pairing)
    frames = []
    for fr in progress(pairs[:max_frames], desc="read frames"):
        with given_by("--image"):
            mono = io.read_image(fr["image"])
        with given_by("--color"):
            rs_color = io.read_image(fr["color"])
        with given_by("--depth"):
            rs_depth = limit_depth(io.read_depth(fr["depth"], scale=depth_scale), max_depth)
        if rs_color.shape[:2] != rs_depth.shape:
            raise RigkitError(
                f"--depth {fr['depth']} is {rs_depth.shape[1]}x{rs_depth.shape[0]} but "
                f"--color {fr['color']} is {rs_color.shape[1]}x{rs_color.shape[0]}; the depth "
                "must be aligned to colour"
            )
        if frames and mono.shape != frames[0][0].shape:
            raise RigkitError(f"--image {fr['image']} differs in size from the first mono image")
        frames.append((mono, rs_color, rs_depth))
    return frames
